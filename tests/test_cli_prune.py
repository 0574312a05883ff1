"""``calibra prune`` end to end on a small synthetic LeRobot dataset."""

from __future__ import annotations

import json

import numpy as np
import pytest

from calibra_engine.cli import main
from calibra_engine.cli.prune import parse_keep
from calibra_engine.coreset.strategies import STRATEGIES
from calibra_engine.formats.detect import load_dataset
from tests.formats.lerobot_fixtures import write_lerobot_v3


@pytest.fixture(scope="module")
def dataset(tmp_path_factory):
    rng = np.random.default_rng(0)
    actions = []
    for _ in range(10):
        t = np.linspace(0, 1, int(rng.integers(30, 50)))[:, None]
        actions.append(np.sin(2 * np.pi * t * rng.uniform(0.5, 2, 4) + rng.uniform(0, 6, 4)))
    return write_lerobot_v3(tmp_path_factory.mktemp("cli") / "ds", actions)


def run_json(capsys, *argv: str) -> dict:
    assert main(["prune", *argv, "--json"]) == 0
    return json.loads(capsys.readouterr().out)


@pytest.mark.parametrize("strategy", STRATEGIES)
def test_cli_runs_every_strategy_of_the_api(dataset, capsys, strategy):
    document = run_json(capsys, str(dataset), "--keep", "3", "--strategy", strategy)
    if strategy == "auto":  # auto reports the strategy it chose
        assert document["strategy"] in set(STRATEGIES) - {"auto"}
    else:
        assert document["strategy"] == strategy
    assert len(document["selected"]) == 3


def test_cli_refuses_a_strategy_the_api_lacks(dataset, capsys):
    with pytest.raises(SystemExit) as exit_info:
        main(["prune", str(dataset), "--strategy", "no-such-strategy"])
    assert exit_info.value.code == 2
    assert "invalid choice: 'no-such-strategy'" in capsys.readouterr().err


@pytest.mark.parametrize(("text", "value"), [("0.3", 0.3), ("1.0", 1.0), ("30", 30), ("1e-1", 0.1)])
def test_parse_keep(text, value):
    parsed = parse_keep(text)
    assert parsed == value and type(parsed) is type(value)


def test_json_document_lists_selection_and_rejections(dataset, capsys):
    document = run_json(capsys, str(dataset), "--keep", "0.3")
    assert (document["strategy"], document["keep"], document["n_requested"]) == ("calibra", 0.3, 3)
    assert len(document["selected"]) == 3 and len(document["rejected"]) == 7
    assert {r["reason"] for r in document["rejected"]} == {"not_selected"}
    deleted = sorted(r["episode_index"] for r in document["rejected"])
    assert document["lerobot_delete_command"].endswith(f"--operation.episode_indices '{deleted}'")
    assert document["summary"]["n_selected"] == 3


def test_summary_output_and_files(dataset, tmp_path, capsys):
    out = tmp_path / "c.csv"
    assert main(["prune", str(dataset), "--keep", "4", "--out", str(out)]) == 0
    printed = capsys.readouterr().out
    assert "kept: 4 of 10 episodes" in printed
    assert "rejected, not selected: 6" in printed
    assert "k-center radius" in printed and "vs random" in printed
    assert "lerobot-edit-dataset --repo_id ds" in printed
    rows = out.read_text().splitlines()
    assert len(rows) == 11 and sum(",selected," in r for r in rows) == 4


@pytest.mark.parametrize("strategy", STRATEGIES)
def test_every_strategy_runs(dataset, capsys, strategy):
    document = run_json(capsys, str(dataset), "--keep", "0.5", "--strategy", strategy)
    assert len(set(document["selected"])) == 5
    assert document["strategy"] == ("calibra" if strategy == "auto" else strategy)


def test_export_dataset_reloads_the_selection(dataset, tmp_path, capsys):
    out = tmp_path / "export"
    document = run_json(capsys, str(dataset), "--keep", "3", "--export-dataset", str(out))
    exported = load_dataset(out)
    batch = load_dataset(dataset)
    kept = np.sort(document["selected"])
    np.testing.assert_array_equal(exported.action, batch.select(kept).action)
    assert main(["prune", str(dataset), "--keep", "3", "--export-dataset", str(out)]) == 2
    assert "pass --force" in capsys.readouterr().err


@pytest.mark.parametrize(
    ("options", "message"),
    [
        (["--keep", "0"], "keep must be a count in [1, 10]"),
        (["--keep", "11"], "found 11"),
        (["--keep", "1.5"], "fraction in (0, 1]"),
        (["--out", "c.txt"], "found 'c.txt'"),
    ],
)
def test_bad_options_exit_2_with_a_message(dataset, tmp_path, capsys, options, message):
    options = [str(tmp_path / o) if o.endswith(".txt") else o for o in options]
    assert main(["prune", str(dataset), *options]) == 2
    assert message in capsys.readouterr().err


def test_embeddings_file_checks(dataset, tmp_path, capsys):
    wrong = tmp_path / "wrong.npy"
    np.save(wrong, np.zeros((9, 4)))
    assert main(["prune", str(dataset), "--embeddings", str(wrong)]) == 2
    assert "shape (10, D)" in capsys.readouterr().err
    pickled = tmp_path / "objects.npy"
    np.save(pickled, np.array([None] * 10, dtype=object), allow_pickle=True)
    assert main(["prune", str(dataset), "--embeddings", str(pickled)]) == 2
    assert "pickle" in capsys.readouterr().err
    good = tmp_path / "good.npy"
    np.save(good, np.arange(20.0).reshape(10, 2) ** 2)
    document = run_json(capsys, str(dataset), "--embeddings", str(good), "--keep", "2")
    assert document["selected"][1] in (0, 9)  # farthest from the central start: an end


def test_empty_directory_is_a_clear_error(tmp_path, capsys):
    assert main(["prune", str(tmp_path)]) == 2
    assert "calibra: error:" in capsys.readouterr().err


def test_manual_marks_on_the_command_line(dataset, capsys):
    document = run_json(
        capsys, str(dataset), "--keep", "0.5", "--keep-episodes", "1,2", "--drop-episodes", "3-4"
    )
    assert document["n_requested"] == 5 and len(document["selected"]) == 5
    assert document["selected"][:2] == [1, 2]  # forced keeps first, inside the budget
    manual = sorted(r["episode_index"] for r in document["rejected"] if r["reason"] == "manual")
    assert manual == [3, 4]
    assert document["summary"]["rejected_by_reason"]["manual"] == 2
    assert document["summary"]["n_manual_keep"] == 2


def test_marks_file_is_what_the_inspector_saves(dataset, tmp_path, capsys):
    from calibra_engine.coreset.marks import Marks, save_marks

    path = save_marks(Marks(frozenset({9}), frozenset({0})), tmp_path / "m.json", dataset="x")
    assert main(["prune", str(dataset), "--keep", "3", "--marks", str(path)]) == 0
    printed = capsys.readouterr().out
    assert "kept: 3 of 10 episodes; 1 kept by hand" in printed
    assert "rejected, manual: 1" in printed


@pytest.mark.parametrize(
    ("argv", "message"),
    [
        (["--keep-episodes", "2", "--drop-episodes", "1-3"], "both keep and drop: 2"),
        (["--drop-episodes", "42"], "not in the dataset: 42"),
        (["--keep-episodes", "1-"], "--keep-episodes: expected episode numbers"),
        (["--keep", "11"], r"count in [1, 10]"),
    ],
)
def test_bad_marks_and_keep_exit_2(dataset, capsys, argv, message):
    assert main(["prune", str(dataset), *argv]) == 2
    assert message in capsys.readouterr().err
