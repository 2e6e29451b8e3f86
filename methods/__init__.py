"""ldbench methods: the plugin contract, the registry and the built-in method families."""

from .base import (
    CAPABILITIES,
    STATUSES,
    BatchSolution,
    Method,
    MethodError,
    Solution,
    Status,
)

__all__ = ["CAPABILITIES", "STATUSES", "BatchSolution", "Method", "MethodError", "Solution", "Status"]
