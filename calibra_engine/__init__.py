"""calibra: audit robot demonstration datasets and select the subset worth training on."""

from calibra_engine.batch import DatasetSource, EpisodeBatch, concat_batches, offsets_from_lengths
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
