"""ldbench bench: metrics, reference optimum, timing, the run matrix, results and reports."""

__version__ = "0.1.0"


class ConfigError(ValueError):
    """A bad run configuration, results directory or command-line value."""
