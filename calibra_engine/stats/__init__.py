"""Bootstrap confidence intervals over episodes (never steps), vectorized."""

from calibra_engine.stats.intervals import (
    BootstrapCI,
    bootstrap_diff_ci,
    bootstrap_mean_ci,
    resample_counts,
)
from calibra_engine.stats.pooled import (
    MAX_BOOTSTRAP_UNITS,
    BootstrapBlocks,
    block_sums,
    bootstrap_blocks,
    bootstrap_statistic_ci,
)

__all__ = [
    "MAX_BOOTSTRAP_UNITS",
    "BootstrapBlocks",
    "BootstrapCI",
    "block_sums",
    "bootstrap_blocks",
    "bootstrap_diff_ci",
    "bootstrap_mean_ci",
    "bootstrap_statistic_ci",
    "resample_counts",
]
