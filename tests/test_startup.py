"""Start-up stays light: ``--help`` and ``audit`` import only what they use (module lists, not timings)."""

from __future__ import annotations

import os
import subprocess
import sys
from pathlib import Path

REPO = Path(__file__).resolve().parents[1]
DEMO = REPO / "assets" / "demo"
NOT_FOR_HELP = {"numpy", "scipy", "sklearn", "pandas", "rich", "pyarrow", "h5py", "mcap", "torch"}
NOT_FOR_AUDIT = {"sklearn", "pandas", "rich", "h5py", "mcap", "torch", "matplotlib"}


def _imported_modules(*args: str) -> set[str]:
    """Dotted module names that ``python -X importtime -m calibra_engine.cli ARGS`` imported."""
    env = {**os.environ, "PYTHONPATH": str(REPO)}
    out = subprocess.run(
        [sys.executable, "-X", "importtime", "-m", "calibra_engine.cli", *args],
        capture_output=True,
        text=True,
        cwd=REPO,
        env=env,
        check=False,
    )
    assert out.returncode in (0, 1), out.stderr[-2000:]
    lines = [line for line in out.stderr.splitlines() if line.startswith("import time:")]
    assert lines, "no -X importtime output"
    return {line.rsplit("|", 1)[1].strip() for line in lines}


def _imported(*args: str) -> set[str]:
    """Top-level packages that ``python -X importtime -m calibra_engine.cli ARGS`` imported."""
    return {name.split(".")[0] for name in _imported_modules(*args)}


def test_help_imports_no_heavy_library():
    imported = _imported("--help")
    assert "calibra_engine" in imported  # the probe does see our own imports
    assert not imported & NOT_FOR_HELP, sorted(imported & NOT_FOR_HELP)


def test_audit_of_a_lerobot_dataset_imports_neither_pandas_nor_sklearn():
    imported = _imported("audit", str(REPO / "assets" / "demo"), "--json")
    assert "pyarrow" in imported  # it did read the parquet files
    assert not imported & NOT_FOR_AUDIT, sorted(imported & NOT_FOR_AUDIT)


def test_audit_of_a_few_thousand_episodes_needs_no_scipy_nor_the_predictor():
    # the duplicate search is exact numpy up to 8,192 episodes; the ratio-rule warning
    # reads the claims and profiles without importing calibra_engine.predict
    names = _imported_modules("audit", str(DEMO))
    assert "calibra_engine.audit.duplicates" in names
    assert not {n for n in names if n.split(".")[0] == "scipy"}
    assert "calibra_engine.predict" not in names
