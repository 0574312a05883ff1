"""The inspector's manual marks per dataset, kept outside the dataset directory.

One JSON file per dataset under ``$CALIBRA_HOME/inspector/marks/`` (``~/.calibra`` when the
variable is unset), named after a hash of the dataset's resolved path, in the format
``calibra prune --marks FILE`` reads (:mod:`calibra_engine.coreset.marks`). The dataset is
never written to.
"""

from __future__ import annotations

import hashlib
import os
from pathlib import Path

import numpy as np
from numpy.typing import NDArray

from calibra_engine.coreset.marks import Marks, load_marks, save_marks
from calibra_engine.errors import CalibraError

__all__ = ["MarksStore"]


class MarksStore:
    """Load and save the marks of one dataset.

    Parameters
    ----------
    dataset_path : str or Path
    home : Path or None, default=None
        The state directory; ``$CALIBRA_HOME`` (else ``~/.calibra``) when None.
    """

    def __init__(self, dataset_path: str | Path, *, home: Path | None = None) -> None:
        home = home or Path(os.environ.get("CALIBRA_HOME") or Path.home() / ".calibra")
        self.dataset = str(Path(dataset_path).resolve())
        digest = hashlib.sha256(self.dataset.encode()).hexdigest()[:16]
        self.path = home / "inspector" / "marks" / f"{Path(self.dataset).name}-{digest}.json"

    def load(self, episode_index: NDArray[np.int64]) -> tuple[Marks, str]:
        """The saved marks restricted to ``episode_index``, and a note ("" when none).

        A missing file is no marks; an unreadable one, or marks of episodes the dataset no
        longer has, are left out with a note (the inspector keeps working).
        """
        if not self.path.exists():
            return Marks(), ""
        try:
            marks = load_marks(self.path)
        except CalibraError as err:
            return Marks(), f"ignored the saved marks: {err}"
        known = set(np.asarray(episode_index).tolist())
        kept = Marks(marks.keep & known, marks.drop & known)
        lost = len(marks.keep) + len(marks.drop) - len(kept.keep) - len(kept.drop)
        note = f"{lost} saved marks name episodes this dataset lacks; left out" if lost else ""
        return kept, note

    def save(self, marks: Marks) -> Path:
        """Write ``marks`` atomically (CalibraError naming the path when it cannot)."""
        return save_marks(marks, self.path, dataset=self.dataset)
