"""``ProblemError``: an invalid problem instance, problem set or set option (a ``ValueError``)."""


class ProblemError(ValueError):
    """An invalid problem instance, problem set or set option."""
