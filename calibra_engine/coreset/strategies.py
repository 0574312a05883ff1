"""Names of the coreset strategies (a constant-only module: the CLI imports it at start-up)."""

from __future__ import annotations

__all__ = ["FILTERING_STRATEGIES", "STRATEGIES"]

STRATEGIES = (
    "calibra",
    "diversity",
    "quality",
    "random",
    "kcenter",
    "herding",
    "facility-location",
    "influence",
    "auto",
)
# strategies that drop episodes with the stage-1 quality filter before ranking
FILTERING_STRATEGIES = frozenset({"calibra", "quality", "influence"})
