"""Planning: the intervention objective, the cross-entropy method and the planners (no drawing)."""

from fallplan.planning.cem import (
    PAPER,
    ROBUST,
    CEMConfig,
    CEMResult,
    CrossEntropyMethod,
)

__all__ = ["PAPER", "ROBUST", "CEMConfig", "CEMResult", "CrossEntropyMethod"]
