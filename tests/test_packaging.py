"""The wheel's package list and data mapping in pyproject.toml match the source tree.

The full check (build, install into a fresh venv, run the CLI) is ``.ci/wheel_check.sh``;
these tests catch a new package missing from the explicit list without building anything.
"""

from pathlib import Path

import pytest

from calibra_engine.claims import claims_dir
from calibra_engine.errors import CalibraError
from calibra_engine.package_data import data_dir, demo_dir

tomllib = pytest.importorskip("tomllib")

ROOT = Path(__file__).resolve().parents[1]
SETUPTOOLS = tomllib.loads((ROOT / "pyproject.toml").read_text())["tool"]["setuptools"]


def test_every_code_package_is_in_the_wheel():
    found = {
        ".".join(init.parent.relative_to(ROOT).parts)
        for top in ("calibra_engine", "inspector", "layouts")
        for init in (ROOT / top).rglob("__init__.py")
    }
    listed = {name for name in SETUPTOOLS["packages"] if name not in SETUPTOOLS["package-dir"]}
    assert listed == found


def test_the_data_mapping_points_at_the_repository_data():
    assert SETUPTOOLS["package-dir"] == {
        "calibra_engine._data.claims": "claims",
        "calibra_engine._data.demo": "assets/demo",
    }
    for package in SETUPTOOLS["package-dir"]:
        assert package in SETUPTOOLS["packages"]
        patterns = SETUPTOOLS["package-data"][package]
        directory = ROOT / SETUPTOOLS["package-dir"][package]
        shipped = {path for pattern in patterns for path in directory.glob(pattern)}
        on_disk = {path for path in directory.rglob("*") if path.is_file()}
        assert shipped == on_disk, f"files of {directory} left out of the wheel"


def test_a_checkout_resolves_the_repository_data(monkeypatch):
    monkeypatch.delenv("CALIBRA_CLAIMS_DIR", raising=False)
    assert claims_dir() == ROOT / "claims"
    assert data_dir("claims") == ROOT / "claims"
    assert demo_dir() == ROOT / "assets" / "demo"
    assert (demo_dir() / "meta" / "info.json").is_file()


def test_the_claims_directory_can_be_overridden(monkeypatch, tmp_path):
    monkeypatch.setenv("CALIBRA_CLAIMS_DIR", str(tmp_path))
    assert claims_dir() == tmp_path


def test_unknown_shipped_data_is_an_error():
    with pytest.raises(CalibraError, match="unknown shipped data 'profiles'"):
        data_dir("profiles")


def test_profile_refuses_to_write_into_an_installed_package(monkeypatch, tmp_path, capsys):
    from calibra_engine import package_data
    from calibra_engine.cli import main

    (tmp_path / "claims" / "profiles").mkdir(parents=True)  # as a wheel's _data/claims
    monkeypatch.setattr(package_data, "_packaged", lambda name: tmp_path / name)
    monkeypatch.delenv("CALIBRA_CLAIMS_DIR", raising=False)
    assert package_data.is_packaged("claims")
    assert main(["profile", str(ROOT / "assets" / "demo"), "--name", "demo"]) == 2
    err = capsys.readouterr().err
    assert "claims of this calibra install are package data" in err
    assert "pass --out-dir DIR" in err
    assert list((tmp_path / "claims" / "profiles").iterdir()) == []
