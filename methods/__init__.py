"""ldbench methods: the plugin contract, the registry and the built-in method families."""

from . import registry
from .base import (
    CAPABILITIES,
    STATUSES,
    BatchSolution,
    Method,
    MethodError,
    Solution,
    Status,
)
from .registry import MethodEntry, available, discover, expand, get, load_plugin, unload_plugin

__all__ = [
    "CAPABILITIES", "STATUSES", "BatchSolution", "Method", "MethodEntry", "MethodError", "Solution", "Status",
    "available", "discover", "expand", "get", "load_plugin", "registry", "unload_plugin",
]
