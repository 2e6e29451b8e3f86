"""The built-in method modules, in the order they are listed. Each module defines ``METHODS``, a list of
``Method`` subclasses. Add a new family's module here."""

MODULES: tuple[str, ...] = (
)
