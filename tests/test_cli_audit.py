"""``calibra audit`` through the CLI: outputs, exit codes, and bad input without tracebacks."""

from __future__ import annotations

import hashlib
import json
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from calibra_engine.cli import main
from tests.formats.lerobot_fixtures import write_lerobot_v21

REPO = Path(__file__).resolve().parents[1]
DEMO = REPO / "assets" / "demo"


def run_cli(*args: str) -> subprocess.CompletedProcess:
    return subprocess.run(
        [sys.executable, "-m", "calibra_engine.cli", *args],
        capture_output=True,
        text=True,
        timeout=120,
        cwd=REPO,
    )


def tree_digest(root: Path) -> str:
    digest = hashlib.sha256()
    for path in sorted(p for p in root.rglob("*") if p.is_file()):
        digest.update(str(path.relative_to(root)).encode())
        digest.update(path.read_bytes())
    return digest.hexdigest()


def test_json_markdown_and_csv_outputs(tmp_path, capsys):
    md, csv = tmp_path / "r.md", tmp_path / "e.csv"
    code = main(["audit", str(DEMO), "--json", "--markdown", str(md), "--episodes-csv", str(csv)])
    assert code == 0
    report = json.loads(capsys.readouterr().out)
    assert report["dataset"]["episodes"] == 60
    assert "| smoothness | jerk_spike_rate |" in md.read_text()
    rows = csv.read_text().splitlines()
    assert rows[0].startswith("episode_index,length,verdict,flags,")
    assert len(rows) == 61
    assert rows[26].split(",")[:3] == ["25", str(report["episodes"][25]["length"]), "FAIL"]


def test_json_out_and_stdout_are_one_document_with_one_line_per_episode(tmp_path, capsys):
    out = tmp_path / "r.json"
    assert main(["audit", str(DEMO), "--json", "--out", str(out)]) == 0
    text = out.read_text()
    assert capsys.readouterr().out == text
    report = json.loads(text)
    lines = text.splitlines()
    start = lines.index('  "episodes": [')
    assert [json.loads(line.rstrip(",")) for line in lines[start + 1 : -2]] == report["episodes"]
    assert lines[-2:] == ["  ]", "}"]
    assert lines[1] == '  "schema_version": "1.0",'  # the head stays indented


def test_audit_never_modifies_the_input(tmp_path):
    before = tree_digest(DEMO)
    assert main(["audit", str(DEMO), "--out", str(tmp_path / "r.json")]) == 0
    assert tree_digest(DEMO) == before


@pytest.mark.parametrize(
    ("make", "expected"),
    [
        (lambda p: p / "missing", "no such file or directory"),
        (lambda p: _pickles(p), "pickle"),
        (lambda p: _corrupt_info(p), "info.json"),
        (lambda p: _unknown_layout(p), "found"),
    ],
    ids=["missing-path", "pickle-dir", "corrupt-info-json", "unknown-layout"],
)
def test_user_errors_exit_2_with_one_line_and_no_traceback(tmp_path, make, expected):
    target = make(tmp_path)
    result = run_cli("audit", str(target))
    assert result.returncode == 2, result.stderr
    assert "Traceback" not in result.stderr
    assert result.stderr.startswith("calibra: error: ")
    assert expected in result.stderr.lower()


def test_bad_option_exits_2():
    result = run_cli("audit", str(DEMO), "--n-resamples", "3")
    assert result.returncode == 2
    assert "n-resamples must be at least 10" in result.stderr


def test_nan_actions_are_a_finding_not_a_crash(tmp_path, capsys):
    rng = np.random.default_rng(0)
    actions = [np.cumsum(rng.normal(size=(80, 3)), axis=0).astype(np.float32) for _ in range(6)]
    actions[2][10, 1] = np.nan
    write_lerobot_v21(tmp_path / "ds", actions)
    assert main(["audit", str(tmp_path / "ds"), "--json"]) == 0
    report = json.loads(capsys.readouterr().out)
    flags = {f["kind"] for f in report["episodes"][2]["flags"]}
    assert "non_finite" in flags
    assert report["episodes"][2]["verdict"] == "FAIL"


def test_help_teaches_with_examples():
    result = run_cli("audit", "--help")
    assert result.returncode == 0
    assert "examples:" in result.stdout and "--episodes-csv" in result.stdout


def _pickles(root: Path) -> Path:
    target = root / "pickles"
    target.mkdir()
    (target / "episode_0.pkl").write_bytes(b"not really a pickle")
    return target


def _corrupt_info(root: Path) -> Path:
    rng = np.random.default_rng(1)
    write_lerobot_v21(root / "ds", [rng.normal(size=(20, 2)).astype(np.float32)])
    (root / "ds" / "meta" / "info.json").write_text("{ not json")
    return root / "ds"


def _unknown_layout(root: Path) -> Path:
    target = root / "stuff"
    target.mkdir()
    (target / "notes.txt").write_text("hello")
    return target


def test_clock_going_backwards_is_a_fail_finding_not_a_load_error(tmp_path, capsys):
    rng = np.random.default_rng(2)
    actions = [np.cumsum(rng.normal(size=(60, 3)), axis=0).astype(np.float32) for _ in range(5)]
    times = [np.arange(60) / 30.0 for _ in range(5)]
    times[3][40:] -= 0.5  # the recorder's clock jumps back half a second at step 40
    write_lerobot_v21(tmp_path / "ds", actions, timestamps=times)
    assert main(["audit", str(tmp_path / "ds"), "--json"]) == 0
    episode = json.loads(capsys.readouterr().out)["episodes"][3]
    flag = next(f for f in episode["flags"] if f["kind"] == "non_monotonic_timestamps")
    assert episode["verdict"] == "FAIL"
    assert flag["claim"] == "check.non_monotonic_timestamps"
    assert flag["frames"] == [[39, 41]]


@pytest.mark.parametrize("n_episodes", [0, 1, 3])
@pytest.mark.parametrize("indent", [None, 2, 4])
def test_report_json_is_its_dict(n_episodes, indent):
    from calibra_engine.reports import DiagnosticReport
    from calibra_engine.reports.report import EpisodeResult, Flag

    flag = Flag("jerk_spikes", 1, "WARN", 0.25, 0.1, "c", 'say "why"', ((2, 4),), "VALIDATED")
    episodes = [
        EpisodeResult(i, 10 + i, "WARN" if i == 1 else "PASS", (flag,) if i == 1 else ())
        for i in range(n_episodes)
    ]
    report = DiagnosticReport(dataset={"path": 'a "b"\n'}, metrics={}, episodes=episodes)
    text = report.to_json(indent=indent)
    assert json.loads(text) == report.to_dict()
    if indent is not None and n_episodes:  # each episode line: the compact encoding
        rows = [json.dumps(e.to_dict(), allow_nan=False) for e in episodes]
        lines = text.splitlines()[-2 - n_episodes : -2]
        assert [line.strip().rstrip(",") for line in lines] == rows
    per_line = [line for line in text.splitlines() if '"episode_index"' in line]
    assert len(per_line) == (min(n_episodes, 1) if indent is None else n_episodes)


@pytest.mark.parametrize(("declared", "expected"), [(10_000, 1), (8_192, 0), ("many", 0)])
def test_a_large_declared_dataset_imports_the_tree_search_beside_the_load(
    tmp_path, monkeypatch, capsys, declared, expected
):
    import calibra_engine.audit.run as run
    from tests.formats.lerobot_fixtures import write_lerobot_v3

    rng = np.random.default_rng(0)
    actions = [np.cumsum(rng.normal(size=(30, 3)), axis=0).astype(np.float32) for _ in range(6)]
    root = write_lerobot_v3(tmp_path / "ds", actions, info_overrides={"total_episodes": declared})
    started = []
    monkeypatch.setattr(run, "import_tree_search", lambda: started.append(True))
    assert main(["audit", str(root), "--json"]) == 0
    assert len(started) == expected  # only from the declared count: 6 episodes need no tree
    assert json.loads(capsys.readouterr().out)["dataset"]["episodes"] == 6


def test_declared_episode_count_reads_only_lerobot_metadata(tmp_path):
    from calibra_engine.formats.detect import declared_episode_count

    (tmp_path / "meta").mkdir()
    info = tmp_path / "meta" / "info.json"
    assert declared_episode_count(tmp_path) is None  # no info.json
    for text, count in [
        ('{"total_episodes": 12}', 12),
        ('{"total_episodes": true}', None),
        ("[1, 2]", None),
        ("{not json", None),
        ("{}", None),
    ]:
        info.write_text(text)
        assert declared_episode_count(tmp_path) == count, text
    info.write_text('{"total_episodes": 12}')
    assert declared_episode_count(tmp_path, format="hdf5") is None
