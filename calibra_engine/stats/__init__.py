"""Bootstrap confidence intervals over episodes (never steps), vectorized."""

from calibra_engine.stats.intervals import (
    BootstrapCI,
    bootstrap_diff_ci,
    bootstrap_mean_ci,
    resample_counts,
)
from calibra_engine.stats.pooled import (
    MAX_BOOTSTRAP_UNITS,
    EpisodeBlocks,
    block_sums,
    bootstrap_statistic_ci,
    episode_blocks,
)

__all__ = [
    "MAX_BOOTSTRAP_UNITS",
    "BootstrapCI",
    "EpisodeBlocks",
    "block_sums",
    "bootstrap_diff_ci",
    "bootstrap_mean_ci",
    "bootstrap_statistic_ci",
    "episode_blocks",
    "resample_counts",
]
