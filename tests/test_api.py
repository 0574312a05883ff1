"""``calibra_engine``'s top-level API: one call per user action, imported on first use."""

import importlib
import json
import subprocess
import sys
from pathlib import Path

import pytest

import calibra_engine

DEMO = Path(__file__).resolve().parents[1] / "assets" / "demo"


@pytest.mark.parametrize("name", sorted(calibra_engine._LAZY))
def test_each_lazy_name_is_the_one_its_module_defines(name):
    module = calibra_engine._LAZY[name]
    try:
        importlib.import_module(module)
    except ModuleNotFoundError:
        pytest.skip(f"{module} is not on this branch yet")
    function = getattr(calibra_engine, name)
    assert (function.__module__, function.__name__) == (module, name)
    assert name in calibra_engine.__all__ and name in dir(calibra_engine)


def test_unknown_names_are_attribute_errors():
    with pytest.raises(AttributeError, match="no attribute 'audit_everything'"):
        calibra_engine.audit_everything  # noqa: B018


def test_importing_the_package_imports_no_action_module():
    probe = "import sys, json, calibra_engine; print(json.dumps(sorted(sys.modules)))"
    out = subprocess.run([sys.executable, "-c", probe], capture_output=True, text=True, check=True)
    loaded = set(json.loads(out.stdout))
    assert not {m for m in set(calibra_engine._LAZY.values()) if m in loaded}


def test_load_then_audit_the_demo():
    batch = calibra_engine.load_dataset(DEMO)
    report = calibra_engine.audit_batch(batch, n_resamples=20)
    assert (batch.n_episodes, len(report.episodes)) == (60, 60)
