"""Run the coreset experiments: ``python -m benchmarks.experiments.run --quick|--full --out results/``.

Writes ``OUT/experiments_<config>.json`` (raw per-seed records, schema below), then the
summary ``OUT/experiments_<config>_summary.json`` and Markdown tables
``OUT/experiments_<config>_tables.md`` (``report.py``), and the PNG plots into ``--img``
(``plots.py``). Units run in ``--jobs`` worker processes, each with ``--threads`` torch
threads; records are sorted, so the output does not depend on scheduling.

Raw JSON: ``{"schema_version", "config_name", "config", "created_utc", "machine",
"torch_version", "wall_s", "records": [...]}``; every record has ``experiment``,
``dataset``, ``variant``, ``seed``, ``method``, ``keep``, ``policy``, ``schedule``,
``n_selected_episodes``, ``n_selected_steps``, ``n_gradient_steps``, ``compute_saved`` and
``heldout_mse`` (real data) or ``success_rate`` (synthetic).
"""

from __future__ import annotations

import argparse
import datetime
import multiprocessing
import os
import platform
import sys
import time
from collections.abc import Iterable, Iterator
from dataclasses import asdict, dataclass, field
from pathlib import Path

from benchmarks.experiments import data, units

SCHEMA_VERSION = "1.0"
SWEEP_METHODS = ("random", "calibra", "quality", "diversity", "kcenter")
SYNTHETIC_METHODS = ("full", "calibra", "random", "diversity", "quality")


@dataclass(frozen=True)
class ExperimentConfig:
    """What one configuration runs (see ``CONFIGS``)."""

    name: str
    datasets: tuple[str, ...]
    seeds: tuple[int, ...]
    methods: tuple[str, ...]
    policies: tuple[str, ...]
    steps: dict = field(default_factory=dict)
    keep: float = 0.3
    faults_datasets: tuple[str, ...] = ()
    length_matched_policies: tuple[str, ...] = ()
    sweep_datasets: tuple[str, ...] = ()
    sweep_variants: tuple[str, ...] = ("clean",)
    sweep_keeps: tuple[float, ...] = (0.05, 0.1, 0.25, 0.5)
    sweep_seeds: tuple[int, ...] = ()
    sweep_methods: tuple[str, ...] = SWEEP_METHODS
    synthetic_seeds: tuple[int, ...] = ()
    synthetic_methods: tuple[str, ...] = SYNTHETIC_METHODS
    synthetic_keeps: tuple[float, ...] = (0.5, 0.3)
    eval_stride: int = 2


ALL_DATASETS = tuple(data.DATASETS)
CONFIGS = {
    "full": ExperimentConfig(
        name="full",
        datasets=ALL_DATASETS,
        seeds=tuple(range(5)),
        methods=data.METHODS,
        policies=("bc_mlp", "act", "diffusion"),
        steps={"bc_mlp": 400, "act": 100, "diffusion": 400},
        faults_datasets=("g1_inspire_lerobot",),
        length_matched_policies=("bc_mlp",),
        sweep_datasets=("g1_inspire_lerobot",),
        sweep_variants=("clean", "faults"),
        sweep_seeds=tuple(range(10)),
        synthetic_seeds=tuple(range(10)),
    ),
    "quick": ExperimentConfig(
        name="quick",
        datasets=ALL_DATASETS,
        seeds=(0, 1),
        methods=data.METHODS,
        policies=("bc_mlp", "act", "diffusion"),
        steps={"bc_mlp": 300, "act": 100, "diffusion": 300},
        length_matched_policies=("bc_mlp",),
        sweep_datasets=("g1_inspire_lerobot",),
        sweep_seeds=(0, 1, 2),
        synthetic_seeds=(0, 1, 2),
        eval_stride=4,
    ),
    "micro": ExperimentConfig(
        name="micro",
        datasets=("so101_bimanual_cloth",),
        seeds=(0, 1),
        methods=("random", "calibra"),
        policies=("bc_mlp",),
        steps={"bc_mlp": 40},
        synthetic_seeds=(0,),
        synthetic_methods=("random", "calibra"),
        synthetic_keeps=(0.3,),
        eval_stride=8,
    ),
}


def build_units(config: ExperimentConfig) -> list[units.Unit]:
    """Every independent unit of ``config``, in a fixed order."""
    out = []
    table1 = [(d, "clean", config.policies) for d in config.datasets]
    table1 += [(d, "faults", config.policies) for d in config.faults_datasets]
    if config.length_matched_policies:
        table1 += [(d, "length_matched", config.length_matched_policies) for d in config.datasets]
    for dataset, variant, policy_names in table1:
        for seed in config.seeds:
            unit = units.Unit(
                "table1", dataset, variant, seed, config.methods, (config.keep,), policy_names,
                config.steps, config.eval_stride,
            )  # fmt: skip
            out.append(unit)
    for dataset in config.sweep_datasets:
        for variant in config.sweep_variants:
            for seed in config.sweep_seeds:
                unit = units.Unit(
                    "sweep", dataset, variant, seed, config.sweep_methods, config.sweep_keeps,
                    ("bc_mlp",), config.steps, config.eval_stride,
                )  # fmt: skip
                out.append(unit)
    for seed in config.synthetic_seeds:
        unit = units.Unit(
            "synthetic", "synthetic_tracking_2d", "clean", seed, config.synthetic_methods,
            config.synthetic_keeps, ("bc_mlp",), {"bc_mlp": config.steps["bc_mlp"]},
        )  # fmt: skip
        out.append(unit)
    return out


def _run_one(args: tuple[units.Unit, int]) -> list[dict]:
    unit, threads = args
    return units.run_unit(unit, threads=threads)


def _progress(chunks: Iterable[list[dict]], work: list, start: float) -> Iterator[list[dict]]:
    for done, chunk in enumerate(chunks, start=1):
        unit = work[done - 1][0]
        elapsed_s = time.perf_counter() - start
        print(f"[{done}/{len(work)}] {unit.experiment} {unit.dataset} {unit.variant} seed "
              f"{unit.seed} ({elapsed_s:.0f} s)", file=sys.stderr, flush=True)  # fmt: skip
        yield chunk


def run_config(config: ExperimentConfig, *, jobs: int = 2, threads: int = 1) -> dict:
    """Run every unit of ``config``; the raw-results document (see module docstring)."""
    start = time.perf_counter()
    work = [(unit, threads) for unit in build_units(config)]
    if jobs > 1:
        context = multiprocessing.get_context("spawn")
        with context.Pool(jobs, maxtasksperchild=4) as pool:
            chunks = list(_progress(pool.imap(_run_one, work, chunksize=1), work, start))
    else:
        chunks = list(_progress(map(_run_one, work), work, start))
    records = [record for chunk in chunks for record in chunk]
    import torch

    return {
        "schema_version": SCHEMA_VERSION,
        "config_name": config.name,
        "config": asdict(config),
        "created_utc": datetime.datetime.now(datetime.UTC).strftime("%Y-%m-%dT%H:%M:%SZ"),
        "machine": {
            "platform": platform.platform(),
            "processor": platform.processor() or platform.machine(),
            "cpu_count": os.cpu_count(),
            "jobs": jobs,
            "torch_threads": threads,
        },
        "torch_version": torch.__version__,
        "wall_s": round(time.perf_counter() - start, 1),
        "records": records,
    }


def main(argv: list[str] | None = None) -> int:
    """CLI entry point."""
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    mode = parser.add_mutually_exclusive_group(required=True)
    for name in CONFIGS:
        mode.add_argument(f"--{name}", dest="config", action="store_const", const=name)
    parser.add_argument("--out", type=Path, default=Path("results"))
    parser.add_argument("--img", type=Path, default=Path("docs/img"))
    parser.add_argument("--jobs", type=int, default=2)
    parser.add_argument("--threads", type=int, default=1)
    parser.add_argument("--no-plots", action="store_true")
    args = parser.parse_args(argv)
    from benchmarks.experiments import report

    results = run_config(CONFIGS[args.config], jobs=args.jobs, threads=args.threads)
    args.out.mkdir(parents=True, exist_ok=True)
    stem = args.out / f"experiments_{args.config}"
    stem.with_suffix(".json").write_text(report.dump_json(results))
    summary = report.summarize(results)
    Path(f"{stem}_summary.json").write_text(report.dump_json(summary))
    Path(f"{stem}_tables.md").write_text(report.render_markdown(summary))
    if not args.no_plots:
        from benchmarks.experiments import plots

        plots.write_plots(results, summary, args.img, prefix=f"experiments_{args.config}")
    print(f"wrote {stem}.json ({len(results['records'])} records, {results['wall_s']} s)")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
