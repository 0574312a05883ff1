"""What a new user hits in the first hour (issue #14 item 6): closed pipes, --help examples,
80-column tables, and commands that say what they wrote."""

from __future__ import annotations

import json
import os
import subprocess
import sys
from pathlib import Path

import pytest

from calibra_engine.cli import build_parser

REPO = Path(__file__).resolve().parents[1]
DEMO = str(REPO / "assets" / "demo")


def _env(**extra: str) -> dict[str, str]:
    return dict(os.environ, PYTHONPATH=str(REPO), **extra)


def _into_closed_pipe(*args: str, env: dict[str, str]) -> subprocess.CompletedProcess:
    """Run ``calibra ARGS`` with stdout a pipe whose reader has already gone (``| head``)."""
    read_end, write_end = os.pipe()
    os.close(read_end)
    try:
        return subprocess.run(
            [sys.executable, "-m", "calibra_engine.cli", *args],
            stdout=write_end,
            stderr=subprocess.PIPE,
            text=True,
            env=env,
            timeout=300,
        )
    finally:
        os.close(write_end)


@pytest.mark.parametrize(
    "args",
    [("outcomes", "list"), ("claims",), ("audit", DEMO), ("--help",)],
    ids=["plain-write", "rich-table", "audit", "help"],
)
def test_closed_stdout_ends_quietly(args: tuple[str, ...], tmp_path: Path) -> None:
    result = _into_closed_pipe(*args, env=_env(CALIBRA_HOME=str(tmp_path)))
    assert "Traceback" not in result.stderr
    assert "BrokenPipe" not in result.stderr
    assert result.returncode in (0, 141)  # --help may fit the pipe before it is noticed
    if args != ("--help",):
        assert result.returncode == 141


def test_outcomes_list_into_head_with_many_rows(tmp_path: Path) -> None:
    lines = [
        json.dumps({"success": 0.5, "fingerprint": {"a": 0.0}, "features": {"a": 0.0}})
        for _ in range(3000)
    ]
    (tmp_path / "many.jsonl").write_text("\n".join(lines) + "\n")
    env = _env(CALIBRA_HOME=str(tmp_path))
    cli = [sys.executable, "-m", "calibra_engine.cli"]
    subprocess.run([*cli, "outcomes", "import", str(tmp_path / "many.jsonl")], env=env, check=True,
                   capture_output=True)  # fmt: skip
    pipeline = subprocess.run(
        f"{sys.executable} -m calibra_engine.cli outcomes list | head -n 2",
        shell=True,
        capture_output=True,
        text=True,
        env=env,
        timeout=300,
    )
    assert len(pipeline.stdout.splitlines()) == 2
    assert "Traceback" not in pipeline.stderr


def test_help_shows_one_example_per_command() -> None:
    parser = build_parser()
    commands = parser._subparsers._group_actions[0].choices
    examples = parser.description.split("examples", 1)[1].splitlines()
    for name in commands:
        shown = [line for line in examples if line.strip().startswith(f"calibra {name} ")]
        shown += [line for line in examples if line.strip() == f"calibra {name}"]
        assert len(shown) == 1, f"calibra --help shows {len(shown)} examples for '{name}'"


def test_audit_table_fits_80_columns_without_cutting_names(monkeypatch, capsys) -> None:
    from calibra_engine.cli import main

    monkeypatch.setenv("COLUMNS", "80")
    assert main(["audit", DEMO]) == 0
    text = capsys.readouterr().out
    lines = text.splitlines()
    assert max(len(line.rstrip()) for line in lines) <= 80
    assert "…" not in text
    assert main(["audit", DEMO, "--json"]) == 0
    report = json.loads(capsys.readouterr().out)
    for name in report["metrics"]:
        assert any(line.strip("│ ").startswith(name + " ") for line in lines), name


def test_prune_out_says_what_it_wrote(tmp_path: Path, capsys) -> None:
    from calibra_engine.cli import main

    out = tmp_path / "keep.json"
    assert main(["prune", DEMO, "--keep", "0.3", "--out", str(out)]) == 0
    n_kept = len(json.loads(out.read_text())["selected"])
    assert f"wrote the {n_kept} kept episode indices to {out}" in capsys.readouterr().err


def test_cli_format_choices_are_the_adapters() -> None:
    # --format offers exactly the adapter registry's names (plus auto), so a new adapter in
    # formats/detect.py needs no CLI change; test_startup checks --help still imports no numpy
    from calibra_engine.cli._common import FORMATS
    from calibra_engine.formats.detect import FORMATS as ADAPTERS

    assert tuple(FORMATS) == ("auto", *ADAPTERS)
