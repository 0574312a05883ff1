"""calibra: audit robot demonstration datasets and select the subset worth training on."""

from typing import TYPE_CHECKING, Any

from calibra_engine.errors import (
    CalibraError,
    ClaimError,
    DatasetError,
    EpisodeError,
    FormatNotRecognizedError,
    MissingDependencyError,
    OptionError,
    SchemaError,
)

__version__ = "0.1.0"

__all__ = [
    "CalibraError",
    "ClaimError",
    "DatasetError",
    "DatasetSource",
    "EpisodeBatch",
    "EpisodeError",
    "FormatNotRecognizedError",
    "MissingDependencyError",
    "OptionError",
    "SchemaError",
    "__version__",
    "concat_batches",
    "offsets_from_lengths",
]

_LAZY = {"DatasetSource", "EpisodeBatch", "concat_batches", "offsets_from_lengths"}

if TYPE_CHECKING:
    from calibra_engine.batch import (
        DatasetSource,
        EpisodeBatch,
        concat_batches,
        offsets_from_lengths,
    )


def __getattr__(name: str) -> Any:
    """Import ``calibra_engine.batch`` (and numpy) on first use, not at ``calibra --help``."""
    if name in _LAZY:
        from calibra_engine import batch

        return getattr(batch, name)
    raise AttributeError(f"module 'calibra_engine' has no attribute {name!r}")
