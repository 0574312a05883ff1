"""Hub ids (org/name) resolved to local LeRobot roots with fake cache layouts; no network."""

from __future__ import annotations

import json
import os
import shutil
import subprocess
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


def test_inspect_resolves_a_hub_id_like_every_command(tmp_path, hf_home, monkeypatch, capsys):
    monkeypatch.setenv("HF_LEROBOT_HOME", str(tmp_path / "lerobot_home"))
    shutil.copytree(DEMO, tmp_path / "lerobot_home" / "acme" / "demo")
    out = tmp_path / "demo.rrd"
    assert main(["inspect", "acme/demo", "--save", str(out)]) == 0
    assert out.stat().st_size > 0
    assert "wrote" in capsys.readouterr().out


def test_inspect_offline_hub_id_exits_2(hf_home, monkeypatch, capsys):
    monkeypatch.setenv("HF_HUB_OFFLINE", "1")
    assert main(["inspect", "lerobot/pusht", "--save", "never.rrd"]) == 2
    assert capsys.readouterr().err.startswith("calibra: error: 'lerobot/pusht' is not a local path")


# -- a real download from a local Hub stand-in (tests/hub_server.py) --------------------------

REPO_ID = "user/dataset"
VIDEO = "videos/chunk-000/observation.images.top/file-000.mp4"
DATA_FILE = "data/chunk-000/file-000.parquet"
PADDING = "meta/padding.bin"  # a file the LeRobot reader does not read


@pytest.fixture
def hub_state():
    pytest.importorskip("huggingface_hub", reason="the download tests need the hub extra")
    from tests.hub_server import HubState, repo_files

    extra = {VIDEO: b"\0" * 4096, "README.md": b"# a dataset\n"}
    return HubState(REPO_ID, repo_files(DEMO, extra=extra))


def _hub_env(tmp_path: Path, url: str | None, *, offline: bool = False) -> dict[str, str]:
    env = {k: v for k, v in os.environ.items() if not k.startswith(("HF_", "HUGGINGFACE_"))}
    env |= {
        "PYTHONPATH": str(DEMO.parents[1]),
        "HF_HOME": str(tmp_path / "hf"),
        "HF_HUB_DISABLE_TELEMETRY": "1",
        "HF_HUB_DISABLE_PROGRESS_BARS": "1",
        "CALIBRA_HOME": str(tmp_path / "calibra"),
        # a stopped server must not be mistaken for a reachable one
        "HF_ENDPOINT": url or "http://127.0.0.1:9",
    }
    if offline:
        env["HF_HUB_OFFLINE"] = "1"
    return env


def _calibra(env: dict[str, str], *args: str) -> subprocess.CompletedProcess:
    return subprocess.run(
        [sys.executable, "-m", "calibra_engine.cli", *args],
        capture_output=True,
        text=True,
        env=env,
        timeout=300,
    )


def _audited(result: subprocess.CompletedProcess) -> dict:
    assert result.returncode == 0, result.stderr
    assert "Traceback" not in result.stderr
    return json.loads(result.stdout)


@pytest.mark.slow  # subprocess downloads from a local Hub stand-in
def test_audit_downloads_meta_and_data_only_then_works_offline(tmp_path, hub_state):
    from tests.hub_server import COMMIT, HubServer

    with HubServer(hub_state) as url:
        report = _audited(_calibra(_hub_env(tmp_path, url), "audit", REPO_ID, "--json"))
    snapshot = tmp_path / "hf" / "hub" / "datasets--user--dataset" / "snapshots" / COMMIT
    assert report["dataset"]["path"] == str(snapshot)
    assert report["dataset"]["episodes"] == 60
    wanted = {n for n in hub_state.files if n.startswith(("meta/", "data/"))}
    assert set(hub_state.requested("GET")) == wanted  # no video, no README
    assert VIDEO not in hub_state.requested("HEAD")
    assert not (snapshot / "videos").exists()
    n_requests = len(hub_state.requests)
    # second run, server gone: from the cache, with or without HF_HUB_OFFLINE
    for offline in (False, True):
        again = _audited(
            _calibra(_hub_env(tmp_path, None, offline=offline), "audit", REPO_ID, "--json")
        )
        assert again["dataset"] == report["dataset"]
    assert len(hub_state.requests) == n_requests


@pytest.mark.slow  # subprocess downloads from a local Hub stand-in
def test_every_dataset_command_takes_the_hub_id(tmp_path, hub_state):
    from tests.hub_server import HubServer

    with HubServer(hub_state) as url:
        assert _calibra(_hub_env(tmp_path, url), "audit", REPO_ID, "--json").returncode == 0
    env = _hub_env(tmp_path, None, offline=True)
    runs = {
        "predict": ("predict", REPO_ID, "--policy", "act", "--json"),
        "certify": ("certify", REPO_ID, "--json"),
        "prune": ("prune", REPO_ID, "--out", str(tmp_path / "keep.json")),
        "compare": ("compare", REPO_ID, str(DEMO), "--json"),
        "profile": ("profile", REPO_ID, "--name", "hub_demo", "--out-dir", str(tmp_path / "p")),
        "report": ("report", REPO_ID, "--html", str(tmp_path / "r.html")),
    }
    for name, args in runs.items():
        result = _calibra(env, *args)
        assert result.returncode in (0, 1), f"{name}: {result.stderr}"  # certify may fail claims
        assert "Traceback" not in result.stderr and "error" not in result.stderr.lower(), name
    assert json.loads((tmp_path / "keep.json").read_text())["selected"]


@pytest.mark.slow  # subprocess downloads from a local Hub stand-in
def test_a_transfer_cut_short_is_resumed_with_a_range_request(tmp_path, hub_state):
    from tests.hub_server import HubServer

    # huggingface_hub writes what it received in 10 MiB chunks and, when the connection
    # drops, asks for the rest with a Range request (within the same run, a few retries)
    chunk = 10 * 1024 * 1024
    hub_state.files[PADDING] = bytes(range(256)) * (11 * 1024 * 1024 // 256)
    hub_state.truncate[PADDING] = chunk + chunk // 20
    with HubServer(hub_state) as url:
        report = _audited(_calibra(_hub_env(tmp_path, url), "audit", REPO_ID, "--json"))
    assert report["dataset"]["episodes"] == 60
    gets = [r for m, p, r in hub_state.requests if m == "GET" and p.endswith(PADDING)]
    assert gets == [None, f"bytes={chunk}-"]
    assert (Path(report["dataset"]["path"]) / PADDING).read_bytes() == hub_state.files[PADDING]


@pytest.mark.slow  # subprocess downloads from a local Hub stand-in
def test_an_interrupted_download_fails_clearly_and_the_next_run_completes_it(tmp_path, hub_state):
    from tests.hub_server import HubServer

    hub_state.truncate[DATA_FILE] = len(hub_state.files[DATA_FILE]) // 2
    hub_state.unavailable.add(DATA_FILE)  # the cut transfer cannot be completed in this run
    with HubServer(hub_state) as url:
        failed = _calibra(_hub_env(tmp_path, url), "audit", REPO_ID)
        assert failed.returncode == 2
        assert "calibra: error: cannot download dataset 'user/dataset'" in failed.stderr
        assert "run the command again (online) to resume" in failed.stderr
        assert "Traceback" not in failed.stderr
        offline = _calibra(_hub_env(tmp_path, None, offline=True), "audit", REPO_ID)
        assert offline.returncode == 2
        assert "the cached copy is incomplete" in offline.stderr
        assert DATA_FILE in offline.stderr
        hub_state.unavailable.clear()
        report = _audited(_calibra(_hub_env(tmp_path, url), "audit", REPO_ID, "--json"))
    assert report["dataset"]["episodes"] == 60
    # the files completed by the failed run are not fetched again; the cut one is
    gets = hub_state.requested("GET")
    assert gets.count(DATA_FILE) == 3  # cut, refused retry, then the next run
    assert gets.count("meta/info.json") == 1
