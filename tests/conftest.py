"""Shared fixtures: where the shared datasets live, and the hypothesis CI profile."""

from __future__ import annotations

import os
import tempfile
from pathlib import Path

import pytest
from hypothesis import settings

settings.register_profile("ci", derandomize=True, deadline=None, max_examples=60)
settings.register_profile("dev", deadline=None, max_examples=40)
settings.load_profile("ci" if os.environ.get("CI") else "dev")

# claim-validation stamps (calibra_engine/claims/validated.py) go to a throwaway directory,
# inherited by the CLI subprocesses, never to the user's ~/.cache
os.environ.setdefault("CALIBRA_CACHE_DIR", tempfile.mkdtemp(prefix="calibra-test-cache-"))

REPO_ROOT = Path(__file__).resolve().parents[1]
DATA_DIR = Path(os.environ.get("CALIBRA_DATA_DIR", REPO_ROOT.parent / "shared" / "datasets"))


def shared_dataset(relative: str) -> Path:
    """Path of a shared dataset; skip (or fail under CI) when it is absent."""
    path = DATA_DIR / relative
    if not path.exists():
        if os.environ.get("CI"):
            pytest.fail(f"CI is set but shared dataset {path} is missing")
        pytest.skip(f"shared dataset {path} not present (set CALIBRA_DATA_DIR)")
    return path


@pytest.fixture
def data_dir() -> Path:
    if not DATA_DIR.exists():
        if os.environ.get("CI"):
            pytest.fail(f"CI is set but {DATA_DIR} is missing")
        pytest.skip(f"shared datasets not present at {DATA_DIR} (set CALIBRA_DATA_DIR)")
    return DATA_DIR
