"""ldbench bench: how answers are graded (grade/), run (run/), reported (report/) and driven from the
command line (cli/)."""

__version__ = "0.1.0"


class ConfigError(ValueError):
    """A bad run configuration, results directory or command-line value."""


class ResultsError(ConfigError):
    """A results directory or file that cannot be read or written (damaged, read-only, a full disk, in use)."""
