"""The audit core: reference, per-episode metrics, flags and verdicts, dataset metrics.

Three drivers use it: the in-memory audit (:mod:`calibra_engine.audit.run`), the streamed,
``--max-memory`` and Ray audit (:mod:`calibra_engine.audit.streaming`) and ``calibra watch``.
"""

from calibra_engine.audit.run import (
    AuditReference,
    audit_batch,
    audit_path,
    dataset_facts,
    measure_reference,
)

__all__ = ["AuditReference", "audit_batch", "audit_path", "dataset_facts", "measure_reference"]
