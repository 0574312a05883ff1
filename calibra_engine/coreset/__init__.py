"""Coreset selection: episode features, quality filter, greedy farthest-point permutation.

The kernels are imported lazily (PEP 562), so that ``calibra_engine.coreset.strategies``
can be read by the CLI at start-up without importing SciPy.
"""

from __future__ import annotations

import importlib
from typing import Any

__all__ = [
    "GreedyPermutation",
    "approximate_greedy_permutation",
    "coverage_mean_distance",
    "facility_location_order",
    "greedy_permutation",
    "herding_order",
    "kcenter_radius",
    "quality_order",
    "random_order",
    "select_order",
]


def __getattr__(name: str) -> Any:
    if name in __all__:
        return getattr(importlib.import_module("calibra_engine.coreset.select"), name)
    raise AttributeError(f"module 'calibra_engine.coreset' has no attribute '{name}'")
