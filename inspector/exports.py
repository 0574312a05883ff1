"""The inspector's exports: the engine's one coreset call, run as background jobs.

Both exports go through :func:`calibra_engine.coreset.api.select_coreset` with the session's
``keep``, manual marks and cached plan, so they select exactly what ``calibra prune`` with the
same ``--keep`` and marks selects.
"""

from __future__ import annotations

from collections.abc import Callable
from pathlib import Path
from typing import Any

from calibra_engine.errors import CalibraError
from inspector.session import DatasetSession

__all__ = ["coreset_list_job", "dataset_copy_job", "session_coreset"]


def session_coreset(session: DatasetSession) -> Any:
    """The current selection as a :class:`calibra_engine.coreset.api.Coreset`.

    Raises
    ------
    CalibraError
        Coreset selection is not importable in this installation.
    """
    try:
        from calibra_engine.coreset.api import select_coreset
    except ImportError as err:
        raise CalibraError(f"coreset export is not available in this installation ({err})") from err
    return select_coreset(
        session.batch, session.report, keep=session.keep_value, marks=session.marks,
        plan=session.plan,
    )  # fmt: skip


def coreset_list_job(session: DatasetSession, path: str, panel: Any) -> Callable[[], None]:
    """A job writing the coreset list (JSON or CSV by suffix) and saying so in the panel."""

    def job() -> None:
        coreset = session_coreset(session)
        written = coreset.write_list(path, dataset_path=session.path)
        panel.gui_status.content = (
            f"Wrote coreset of {len(coreset.selection.selected)} to `{written}`"
        )

    return job


def dataset_copy_job(session: DatasetSession, out_dir: str, panel: Any) -> Callable[[], None]:
    """A job copying the selected episodes into a new dataset in the source format."""

    def job() -> None:
        coreset = session_coreset(session)
        coreset.export_dataset(session.path, session.batch, Path(out_dir))
        panel.gui_status.content = (
            f"Exported {len(coreset.selection.selected)} episodes to `{out_dir}`"
        )

    return job
