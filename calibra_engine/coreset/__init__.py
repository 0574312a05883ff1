"""Coreset selection: episode features, quality filter, greedy farthest-point permutation."""

from calibra_engine.coreset.select import (
    GreedyPermutation,
    approximate_greedy_permutation,
    coverage_mean_distance,
    facility_location_order,
    greedy_permutation,
    herding_order,
    kcenter_radius,
    quality_order,
    random_order,
    select_order,
)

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
