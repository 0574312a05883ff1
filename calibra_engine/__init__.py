"""calibra: audit robot demonstration datasets and select the subset worth training on.

The main API, one call per user action (imported on first use, so ``import calibra_engine``
stays light)::

    import calibra_engine as calibra

    batch = calibra.load_dataset("assets/demo")          # any supported format -> EpisodeBatch
    report = calibra.audit_batch(batch)                  # or calibra.audit_path("assets/demo")
    coreset = calibra.select_coreset(batch, report, keep=0.3)
    prediction = calibra.predict_batch(batch, policy="act")  # or predict_dataset(path, ...)
"""

from __future__ import annotations

import importlib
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

# public name -> module that defines it, imported by __getattr__ on first use (numpy and the
# format libraries are not imported by ``import calibra_engine`` or ``calibra --help``)
_LAZY = {
    "DatasetSource": "calibra_engine.batch",
    "EpisodeBatch": "calibra_engine.batch",
    "concat_batches": "calibra_engine.batch",
    "offsets_from_lengths": "calibra_engine.batch",
    "load_dataset": "calibra_engine.formats.detect",
    "audit_batch": "calibra_engine.audit.run",
    "audit_path": "calibra_engine.audit.run",
    "select_coreset": "calibra_engine.coreset.api",
    "predict_batch": "calibra_engine.predict.api",
    "predict_dataset": "calibra_engine.predict.api",
}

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
    "audit_batch",
    "audit_path",
    "concat_batches",
    "load_dataset",
    "offsets_from_lengths",
    "predict_batch",
    "predict_dataset",
    "select_coreset",
]


if TYPE_CHECKING:
    from calibra_engine.audit.run import audit_batch, audit_path
    from calibra_engine.batch import (
        DatasetSource,
        EpisodeBatch,
        concat_batches,
        offsets_from_lengths,
    )
    from calibra_engine.coreset.api import select_coreset
    from calibra_engine.formats.detect import load_dataset
    from calibra_engine.predict.api import predict_batch, predict_dataset


def __getattr__(name: str) -> Any:
    """Import the module defining ``name`` on first use (see ``_LAZY``)."""
    if name in _LAZY:
        return getattr(importlib.import_module(_LAZY[name]), name)
    raise AttributeError(f"module 'calibra_engine' has no attribute '{name}'")


def __dir__() -> list[str]:
    return sorted(set(globals()) | set(_LAZY))
