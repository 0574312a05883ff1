"""The Ray Data backend: same chunks, same function, so the same report as the local backend."""

from __future__ import annotations

import json
import shutil
import sys
from pathlib import Path

import pytest

from calibra_engine.audit.chunk_scoring import measure_context
from calibra_engine.audit.streaming import audit_streaming, chunk_bounds, open_source
from calibra_engine.claims import load_claims
from calibra_engine.cli import main
from calibra_engine.errors import DatasetError, MissingDependencyError

DEMO = Path(__file__).resolve().parents[1] / "assets" / "demo"
NEEDS_RAY = "needs Ray Data, the optional extra: pip install 'calibra[ray]'"


def test_missing_ray_names_the_extra(monkeypatch):
    from calibra_engine.audit.distributed import ray_map_chunks

    monkeypatch.setitem(sys.modules, "ray", None)  # import raises ImportError
    with pytest.raises(MissingDependencyError, match=r"pip install 'calibra\[ray\]'"):
        ray_map_chunks()


@pytest.fixture(scope="module")
def ray_instance():
    ray = pytest.importorskip("ray", reason=NEEDS_RAY)
    pytest.importorskip("ray.data", reason=NEEDS_RAY)
    ray.init(num_cpus=2, include_dashboard=False, log_to_driver=False, logging_level="ERROR")
    yield ray
    ray.shutdown()


def without_backend(report: dict) -> str:
    report["dataset"]["streaming"].pop("backend")
    return json.dumps(report, sort_keys=True)


@pytest.mark.slow
def test_ray_report_equals_local(ray_instance):
    from calibra_engine.audit.distributed import ray_map_chunks

    claims = load_claims()
    options = {"claims": claims, "max_chunk_steps": 2000, "max_reference_steps": 10**6}
    local = audit_streaming(open_source(DEMO), **options)
    remote = audit_streaming(
        open_source(DEMO), map_chunks=ray_map_chunks(), backend="ray", **options
    )
    assert remote.dataset["streaming"]["backend"] == "ray"
    assert remote.dataset["streaming"]["n_chunks"] == 5
    assert without_backend(remote.to_dict()) == without_backend(local.to_dict())


@pytest.mark.slow
def test_cli_backend_ray_equals_local(ray_instance, capsys):
    assert main(["audit", str(DEMO), "--backend", "ray", "--json"]) == 0
    remote = json.loads(capsys.readouterr().out)
    assert main(["audit", str(DEMO), "--max-memory", "2GiB", "--json"]) == 0
    local = json.loads(capsys.readouterr().out)
    assert remote["dataset"]["streaming"]["backend"] == "ray"
    assert without_backend(remote) == without_backend(local)


@pytest.mark.slow
def test_a_worker_dataset_error_reaches_the_driver(ray_instance, tmp_path):
    from calibra_engine.audit.distributed import ray_map_chunks

    root = tmp_path / "demo"
    shutil.copytree(DEMO, root)
    source = open_source(root)
    context = measure_context(source.read_range(0, 60), load_claims())
    data = root / "data" / "chunk-000" / "file-000.parquet"
    data.write_bytes(data.read_bytes()[:200])  # truncated after planning
    bounds = chunk_bounds(source.episode_lengths, max_steps=5000)
    pairs = list(zip(bounds[:-1].tolist(), bounds[1:].tolist(), strict=True))
    with pytest.raises(DatasetError, match=r"data/chunk-000/file-000\.parquet"):
        ray_map_chunks()(source, pairs, context)  # the plan travels without decoded data
