"""Hub ids (org/name) resolved to local LeRobot roots with fake cache layouts; no network."""

from __future__ import annotations

import json
import os
import shutil
import sys
import types
from pathlib import Path

import pytest

from calibra_engine.cli import main
from calibra_engine.errors import DatasetError, MissingDependencyError
from calibra_engine.formats.hub import find_local, is_hub_id, resolve_dataset_path

DEMO = Path(__file__).resolve().parents[1] / "assets" / "demo"


@pytest.fixture
def hf_home(tmp_path, monkeypatch):
    """An empty HF_HOME; no LeRobot/Hub cache overrides, downloads allowed."""
    home = tmp_path / "hf"
    monkeypatch.setenv("HF_HOME", str(home))
    for name in ("HF_LEROBOT_HOME", "HF_HUB_CACHE", "HF_HUB_OFFLINE"):
        monkeypatch.delenv(name, raising=False)
    return home


def fake_root(path: Path) -> Path:
    (path / "meta").mkdir(parents=True)
    (path / "meta" / "info.json").write_text("{}")
    return path


@pytest.mark.parametrize(
    ("text", "expected"),
    [
        ("lerobot/pusht", True),
        ("my-org/so101_pick.v2", True),
        ("pusht", False),  # no org
        ("a/b/c", False),  # a nested path
        ("/abs/path", False),
        ("./rel/x", False),
        ("runs/demo.hdf5", False),  # a data file name
    ],
)
def test_is_hub_id(text, expected):
    assert is_hub_id(text) is expected


def test_an_existing_path_is_returned_unchanged(hf_home):
    assert resolve_dataset_path(str(DEMO)) == DEMO


def test_root_holding_the_dataset_wins(tmp_path, hf_home):
    root = fake_root(tmp_path / "mine")
    fake_root(hf_home / "lerobot" / "lerobot" / "pusht")  # also cached: --root comes first
    assert resolve_dataset_path("lerobot/pusht", root=root) == root


def test_root_parent_of_org_name(tmp_path, hf_home):
    expected = fake_root(tmp_path / "datasets" / "lerobot" / "pusht")
    assert resolve_dataset_path("lerobot/pusht", root=tmp_path / "datasets") == expected


def test_lerobot_home_cache(tmp_path, hf_home, monkeypatch):
    monkeypatch.setenv("HF_LEROBOT_HOME", str(tmp_path / "lerobot_home"))
    expected = fake_root(tmp_path / "lerobot_home" / "lerobot" / "pusht")
    assert resolve_dataset_path("lerobot/pusht") == expected


def test_hub_cache_snapshot_named_by_refs_main(hf_home):
    repo = hf_home / "hub" / "datasets--lerobot--pusht"
    fake_root(repo / "snapshots" / "aaa111")
    named = fake_root(repo / "snapshots" / "bbb222")
    os.utime(repo / "snapshots" / "aaa111", (4e9, 4e9))  # newer, but refs/main names bbb222
    (repo / "refs").mkdir()
    (repo / "refs" / "main").write_text("bbb222\n")
    assert resolve_dataset_path("lerobot/pusht") == named


def test_hub_cache_newest_snapshot_without_refs(hf_home):
    repo = hf_home / "hub" / "datasets--lerobot--pusht"
    fake_root(repo / "snapshots" / "old")
    newest = fake_root(repo / "snapshots" / "new")
    os.utime(repo / "snapshots" / "old", (1e9, 1e9))
    os.utime(newest, (2e9, 2e9))
    assert resolve_dataset_path("lerobot/pusht") == newest


def test_a_snapshot_without_info_json_is_not_a_dataset(hf_home):
    (hf_home / "hub" / "datasets--lerobot--pusht" / "snapshots" / "abc" / "data").mkdir(
        parents=True
    )
    lookup = find_local("lerobot/pusht")
    assert lookup.found is None
    # searched: LeRobot cache, then the hub cache's snapshots directory
    assert lookup.searched == (
        hf_home / "lerobot" / "lerobot" / "pusht",
        hf_home / "hub" / "datasets--lerobot--pusht" / "snapshots",
    )


def test_offline_names_every_directory_it_looked_in(tmp_path, hf_home, monkeypatch):
    monkeypatch.setenv("HF_HUB_OFFLINE", "1")
    with pytest.raises(DatasetError, match="HF_HUB_OFFLINE is set") as caught:
        resolve_dataset_path("lerobot/pusht", root=tmp_path / "nowhere")
    message = str(caught.value)
    assert str(tmp_path / "nowhere" / "lerobot" / "pusht") in message
    assert str(hf_home / "lerobot" / "lerobot" / "pusht") in message
    assert str(hf_home / "hub" / "datasets--lerobot--pusht" / "snapshots") in message


def test_download_off_is_a_dataset_error(hf_home):
    with pytest.raises(DatasetError, match="downloads are off"):
        resolve_dataset_path("lerobot/pusht", download=False)


def test_missing_huggingface_hub_names_the_extra(hf_home, monkeypatch):
    monkeypatch.setitem(sys.modules, "huggingface_hub", None)  # import raises ImportError
    with pytest.raises(MissingDependencyError, match=r"pip install 'calibra\[hub\]'"):
        resolve_dataset_path("lerobot/pusht")


def fake_hub(monkeypatch, snapshot_download) -> None:
    module = types.ModuleType("huggingface_hub")
    module.snapshot_download = snapshot_download
    monkeypatch.setitem(sys.modules, "huggingface_hub", module)


def test_download_fetches_only_meta_and_data(tmp_path, hf_home, monkeypatch):
    calls = []

    def snapshot_download(repo_id, **options):
        calls.append((repo_id, options))
        return str(fake_root(tmp_path / "downloaded"))

    fake_hub(monkeypatch, snapshot_download)
    assert resolve_dataset_path("lerobot/pusht") == tmp_path / "downloaded"
    assert calls == [
        ("lerobot/pusht", {"repo_type": "dataset", "allow_patterns": ["meta/*", "data/*"]})
    ]


def test_failed_download_is_a_dataset_error(hf_home, monkeypatch):
    def snapshot_download(repo_id, **options):
        raise ConnectionError("Temporary failure in name resolution")

    fake_hub(monkeypatch, snapshot_download)
    with pytest.raises(DatasetError, match="ConnectionError: Temporary failure") as caught:
        resolve_dataset_path("lerobot/pusht")
    assert "looked in" in str(caught.value)


def test_download_without_info_json_is_a_dataset_error(tmp_path, hf_home, monkeypatch):
    (tmp_path / "model_repo").mkdir()
    fake_hub(monkeypatch, lambda repo_id, **options: str(tmp_path / "model_repo"))
    with pytest.raises(DatasetError, match=r"holds no meta/info\.json"):
        resolve_dataset_path("lerobot/pusht")


def test_cli_offline_hub_id_exits_2(hf_home, monkeypatch, capsys):
    monkeypatch.setenv("HF_HUB_OFFLINE", "1")
    assert main(["audit", "lerobot/pusht"]) == 2
    err = capsys.readouterr().err
    assert err.startswith("calibra: error: 'lerobot/pusht' is not a local path")
    assert str(hf_home / "lerobot" / "lerobot" / "pusht") in err


def test_cli_audits_a_hub_id_found_under_root(tmp_path, hf_home, capsys):
    shutil.copytree(DEMO, tmp_path / "acme" / "demo")
    assert main(["audit", "acme/demo", "--root", str(tmp_path), "--json"]) == 0
    report = json.loads(capsys.readouterr().out)
    assert report["dataset"]["episodes"] == 60
    assert report["dataset"]["path"] == str(tmp_path / "acme" / "demo")
