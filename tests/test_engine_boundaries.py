"""The engine never imports UI code, and `import calibra_engine` stays light."""

from __future__ import annotations

import json
import subprocess
import sys

UI_MODULES = ("viser", "rerun", "inspector", "layouts")


def _modules_after(code: str) -> set[str]:
    probe = f"import sys, json\n{code}\nprint(json.dumps(sorted(sys.modules)))"
    out = subprocess.run([sys.executable, "-c", probe], capture_output=True, text=True, check=True)
    return set(json.loads(out.stdout.splitlines()[-1]))


def test_audit_path_imports_no_ui_module(tmp_path):
    modules = _modules_after(
        "from calibra_engine.audit import audit_path\n"
        "from calibra_engine.cli import build_parser\n"
        "build_parser()\n"
        "audit_path('assets/demo', n_resamples=20)"
    )
    leaked = {m for m in modules if m.split(".")[0] in UI_MODULES}
    assert not leaked, f"engine imported UI modules: {sorted(leaked)[:10]}"


def test_importing_the_package_does_not_load_format_libraries():
    modules = _modules_after("import calibra_engine")
    heavy = {"h5py", "mcap", "pyarrow", "sklearn", "scipy"} & {m.split(".")[0] for m in modules}
    assert not heavy, heavy
