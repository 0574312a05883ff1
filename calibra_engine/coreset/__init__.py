"""Coreset selection: episode features, quality filter, strategies, the ``keep`` rule.

The use-case call is :func:`select_coreset` (:mod:`calibra_engine.coreset.api`); the strategy
registry is :mod:`calibra_engine.coreset.strategies`. Names are imported lazily (PEP 562), so
that ``calibra_engine.coreset.strategies`` can be read by the CLI at start-up without
importing SciPy.
"""

from __future__ import annotations

import importlib
from typing import Any

_KERNELS = (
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
)
_HOMES = {
    **dict.fromkeys(_KERNELS, "select"),
    "Coreset": "api",
    "select_coreset": "api",
    "Marks": "marks",
    "load_marks": "marks",
    "parse_episode_list": "marks",
    "n_for_keep": "keep",
    "parse_keep": "keep",
    "STRATEGIES": "strategies",
    "Strategy": "strategies",
    "register": "strategies",
}

__all__ = sorted(_HOMES)


def __getattr__(name: str) -> Any:
    if name in _HOMES:
        return getattr(importlib.import_module(f"calibra_engine.coreset.{_HOMES[name]}"), name)
    raise AttributeError(f"module 'calibra_engine.coreset' has no attribute '{name}'")
