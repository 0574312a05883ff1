"""The inspector's job runner: long work on one background thread, progress in the panel.

Open, re-audit, re-plan, exports and prediction run here, so panel callbacks return at once
and the panel never freezes. One worker thread runs the jobs in submission order.
"""

from __future__ import annotations

import traceback
from collections.abc import Callable
from concurrent.futures import Future, ThreadPoolExecutor
from typing import Any

from calibra_engine.errors import CalibraError

__all__ = ["JobRunner"]


class JobRunner:
    """One worker thread whose jobs animate the panel's progress bar and report errors.

    Parameters
    ----------
    panel : inspector.panel.PanelHandles
        Its ``gui_progress`` and ``gui_status`` show what runs.
    on_error : callable taking str
        Shows an error message (panel, notification, terminal).
    """

    def __init__(self, panel: Any, *, on_error: Callable[[str], None]) -> None:
        self.panel = panel
        self.on_error = on_error
        self.closed = False
        self._executor = ThreadPoolExecutor(max_workers=1, thread_name_prefix="calibra-inspect")

    def submit(self, label: str, job: Callable[[], None], *, quiet: bool = False) -> Future | None:
        """Run ``job`` on the worker with an animated progress bar; errors go to the panel.

        Parameters
        ----------
        label : str
            What the job does, as a gerund phrase ("opening demo").
        quiet : bool, default=False
            Leave the status line alone while the job runs.

        Returns
        -------
        Future or None
            None once the runner is closed.
        """
        if self.closed:
            return None
        return self._executor.submit(self._run, label, job, quiet)

    def _run(self, label: str, job: Callable[[], None], quiet: bool) -> None:
        panel = self.panel
        panel.gui_progress.animated = True
        busy = f"_{label}…_"
        if not quiet:
            panel.gui_status.content = busy
        try:
            job()
            if panel.gui_status.content == busy:
                panel.gui_status.content = f"Done: {label}."
        except CalibraError as err:
            self.on_error(str(err))
        except Exception:
            traceback.print_exc()  # a bug: keep the traceback, keep the server alive
            self.on_error(f"internal error while {label} (traceback on the terminal)")
            raise
        finally:
            panel.gui_progress.animated = False
            panel.gui_progress.value = 100.0

    def close(self) -> None:
        """Refuse new jobs, cancel queued ones and wait for the running one."""
        self.closed = True
        self._executor.shutdown(wait=True, cancel_futures=True)
