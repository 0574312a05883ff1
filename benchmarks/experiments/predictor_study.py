"""Predictor study: does ``calibra predict``'s score rank measured training outcomes?

``python -m benchmarks.experiments.predictor_study --config full --out results --img docs/img``

Two phases, so the predictor can be re-scored without retraining:

1. ``train``: every graded dataset (``graded.py``) x policy x seed is trained and measured;
   records go to ``OUT/predictor_study_<config>_outcomes.json`` after each dataset (a rerun
   resumes: datasets already recorded are skipped).
2. ``score``: every dataset is rebuilt (deterministic), audited and scored by the predictor's
   one code path (``predict_policies``, default weights, an empty outcome store); then per
   policy family the Spearman rank correlation of score with outcome (bootstrap 95% CI,
   two-sided p), before calibration and after leave-one-out calibration (each dataset's
   score from ``fit_weights`` refitted on the others). Writes
   ``OUT/predictor_study_<config>.json`` and ``--img``/``predictor_study_<config>.png``.

Outcome per dataset and policy is the mean over seeds of closed-loop success (synthetic) or a
success proxy for real data: ``min(1, mse_clean / mse)`` with ``mse_clean`` the held-out MSE
of the clean full pool of the same dataset and policy (1 for that pool itself).
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import time
from dataclasses import asdict, dataclass
from pathlib import Path

import numpy as np

from benchmarks.experiments import graded, policies
from benchmarks.experiments.study_stats import spearman_ci

SCHEMA_VERSION = "1.0"
PREDICTOR_POLICY = {"bc_mlp": "bc-mlp", "act": "act", "diffusion": "diffusion"}
REAL_SOURCES = ("piper_act_pickplace", "so101_bimanual_cloth", "g1_inspire_lerobot")


@dataclass(frozen=True)
class StudyConfig:
    """Datasets, policies, seeds and gradient steps of one configuration."""

    name: str
    datasets: tuple[graded.GradedDataset, ...]
    policies: tuple[str, ...]
    seeds: tuple[int, ...]
    steps: dict


def _full_datasets() -> tuple[graded.GradedDataset, ...]:
    out = [
        graded.GradedDataset("synthetic", "glitch", rate, n)
        for n in (40, 80)
        for rate in (0.0, 0.2, 0.4, 0.6)
    ]
    out += [graded.GradedDataset("synthetic", "duplicate", 0.5, n) for n in (40, 80)]
    mixes = (("clean", 0.0), ("smooth", 0.2), ("smooth", 0.5), ("all", 0.2), ("all", 0.5))
    out += [graded.GradedDataset(s, m, r, 1.0) for s in REAL_SOURCES for m, r in mixes]
    out += [
        graded.GradedDataset("g1_inspire_lerobot", "clean", 0.0, 0.5),
        graded.GradedDataset("g1_inspire_lerobot", "all", 0.3, 0.5),
    ]
    return tuple(out)


MICRO_MIXES = (
    ("glitch", 0.0),
    ("glitch", 0.25),
    ("glitch", 0.5),
    ("glitch", 0.75),
    ("duplicate", 0.5),
)
CONFIGS = {
    "full": StudyConfig(
        "full",
        _full_datasets(),
        ("bc_mlp", "act", "diffusion"),
        (0, 1),
        {"bc_mlp": 400, "act": 150, "diffusion": 400},
    ),
    "micro": StudyConfig(
        "micro",
        (
            *(
                graded.GradedDataset("synthetic", mix, rate, n)
                for n in (12, 16)
                for mix, rate in MICRO_MIXES
            ),
            graded.GradedDataset("synthetic", "glitch", 0.1, 20),
        ),
        ("bc_mlp",),
        (0,),
        {"bc_mlp": 20},
    ),
}


def _write_json(path: Path, document: dict) -> None:
    from calibra_engine.atomic import write_text_atomic

    write_text_atomic(path, json.dumps(document, indent=1, sort_keys=True) + "\n")


def train(config: StudyConfig, out: Path) -> dict:
    """Phase 1: measure every dataset x policy x seed (resuming from ``out``'s records)."""
    path = out / f"predictor_study_{config.name}_outcomes.json"
    document = json.loads(path.read_text()) if path.is_file() else {"records": []}
    done = {r["dataset"] for r in document["records"]}
    policies.configure_torch(1)
    started = time.perf_counter()
    for dataset in config.datasets:
        if dataset.name in done:
            continue
        built = graded.build(dataset)
        for policy in config.policies:
            for seed in config.seeds:
                t0 = time.perf_counter()
                value = graded.measure(
                    built, policy, n_gradient_steps=config.steps[policy], seed=seed
                )
                document["records"].append(
                    asdict(dataset)
                    | {
                        "dataset": dataset.name,
                        "policy": policy,
                        "seed": seed,
                        "n_gradient_steps": config.steps[policy],
                        "n_train_episodes": built.train.n_episodes,
                        "outcome": "success_rate" if built.heldout is None else "heldout_mse",
                        "value": value,
                        "train_s": round(time.perf_counter() - t0, 2),
                    }
                )
        document |= {
            "schema_version": SCHEMA_VERSION,
            "config": config.name,
            "machine": f"{platform.system()} {platform.machine()}, {os.cpu_count()} cpus",
            "torch_threads": 1,
        }
        _write_json(path, document)
        print(f"{dataset.name}: done ({time.perf_counter() - started:.0f} s)", flush=True)
    return document


def _success_table(records: list[dict]) -> dict[tuple[str, str], float]:
    """(dataset, policy) -> outcome in [0, 1] (mean over seeds; proxy for held-out MSE)."""
    values: dict[tuple[str, str], list[float]] = {}
    for r in records:
        values.setdefault((r["dataset"], r["policy"]), []).append(r["value"])
    mean = {key: float(np.mean(v)) for key, v in values.items()}
    by_name = {r["dataset"]: r for r in records}
    out = {}
    for (name, policy), value in mean.items():
        r = by_name[name]
        if r["outcome"] == "success_rate":
            out[(name, policy)] = value
            continue
        clean = graded.GradedDataset(r["source"], "clean", 0.0, 1.0).name
        out[(name, policy)] = min(1.0, mean[(clean, policy)] / value)
    return out


def _scores(config: StudyConfig) -> dict[str, dict]:
    """Dataset name -> predictor policy -> {heuristic_score, features, deductions}."""
    import tempfile

    from calibra_engine.claims import load_claims
    from calibra_engine.predict.api import claim_confidences, predict_policies
    from calibra_engine.predict.store import OutcomeStore

    claims = load_claims()
    confidences = claim_confidences(claims)
    empty = OutcomeStore(Path(tempfile.gettempdir()) / "calibra-study-no-store" / "none.sqlite")
    names = [PREDICTOR_POLICY[p] for p in config.policies]
    out = {}
    for dataset in config.datasets:
        predictions = predict_policies(
            graded.build(dataset).train,
            policies=names,
            dataset_class=dataset.dataset_class,
            claims=claims,
            confidences=confidences,
            store=empty,
            weights="default",
        )
        out[dataset.name] = {
            p.policy: {
                "heuristic_score": p.heuristic_score,
                "features": p.features,
                "deductions": {d.claim_id: round(d.points, 3) for d in p.deductions},
            }
            for p in predictions
        }
    return out


def _loo_scores(features: list[dict], success: list[float], policy: str) -> list[float]:
    """Each dataset's score from weights refitted (``fit_weights``) on all the others."""
    from calibra_engine.claims import load_claims
    from calibra_engine.predict.calibrate import fit_weights
    from calibra_engine.predict.rubric import default_weights
    from calibra_engine.predict.store import Outcome

    default = default_weights(load_claims(), policy)
    outcomes = [
        Outcome(success=s, fingerprint={}, features=f)
        for f, s in zip(features, success, strict=True)
    ]
    scores = []
    for i, x in enumerate(features):
        fit = fit_weights(outcomes[:i] + outcomes[i + 1 :], default, policy=policy)
        deduction = sum(fit.weights.get(c, 0.0) * v for c, v in x.items())
        scores.append(float(np.clip(100.0 - deduction, 0.0, 100.0)))
    return scores


def analyse(config: StudyConfig, records: list[dict], scores: dict[str, dict]) -> list[dict]:
    """Per policy family and subset: rho before/after leave-one-out calibration, MAE."""
    from calibra_engine.predict.calibrate import MIN_OUTCOMES

    success = _success_table(records)
    rows = []
    for policy in config.policies:
        name = PREDICTOR_POLICY[policy]
        datasets = [d for d in config.datasets if (d.name, policy) in success]
        y = [success[(d.name, policy)] for d in datasets]
        before = [scores[d.name][name]["heuristic_score"] for d in datasets]
        features = [scores[d.name][name]["features"] for d in datasets]
        # leave-one-out refits need MIN_OUTCOMES datasets besides the one left out
        after = _loo_scores(features, y, name) if len(datasets) > MIN_OUTCOMES else None
        subsets = {"all": [True] * len(datasets)}
        subsets["synthetic"] = [d.source == "synthetic" for d in datasets]
        subsets["real"] = [d.source != "synthetic" for d in datasets]
        for subset, keep in subsets.items():
            idx = [i for i, k in enumerate(keep) if k]
            if len(idx) < 3:
                continue
            ys = np.array([y[i] for i in idx])
            row = {"policy": name, "subset": subset, "n": len(idx)}
            row["before"] = spearman_ci(np.array([before[i] for i in idx]), ys)
            row["mae_before"] = float(
                np.mean(np.abs(np.array([before[i] for i in idx]) - 100 * ys))
            )
            if after is not None:
                row["after_loo"] = spearman_ci(np.array([after[i] for i in idx]), ys)
                row["mae_after_loo"] = float(
                    np.mean(np.abs(np.array([after[i] for i in idx]) - 100 * ys))
                )
            rows.append(row)
    return rows


def score(config: StudyConfig, out: Path, img: Path | None) -> dict:
    """Phase 2: score every dataset with the current predictor and analyse (see module doc)."""
    outcomes = json.loads((out / f"predictor_study_{config.name}_outcomes.json").read_text())
    scores = _scores(config)
    summary = analyse(config, outcomes["records"], scores)
    document = {
        "schema_version": SCHEMA_VERSION,
        "config": config.name,
        "datasets": [asdict(d) | {"name": d.name} for d in config.datasets],
        "success": {f"{k[0]}|{k[1]}": v for k, v in _success_table(outcomes["records"]).items()},
        "scores": scores,
        "summary": summary,
    }
    _write_json(out / f"predictor_study_{config.name}.json", document)
    if img is not None:
        from benchmarks.experiments.study_stats import plot_study

        plot_study(document, img / f"predictor_study_{config.name}.png")
    return document


def main(argv: list[str] | None = None) -> int:
    """Command line: ``--config``, ``--out``, ``--img``, ``--phase train|score|both``."""
    from benchmarks.experiments.study_stats import markdown_table

    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--config", choices=sorted(CONFIGS), default="full")
    parser.add_argument("--out", type=Path, default=Path("results"))
    parser.add_argument("--img", type=Path, default=None)
    parser.add_argument("--phase", choices=("train", "score", "both"), default="both")
    args = parser.parse_args(argv)
    config = CONFIGS[args.config]
    args.out.mkdir(parents=True, exist_ok=True)
    if args.phase in ("train", "both"):
        train(config, args.out)
    if args.phase in ("score", "both"):
        document = score(config, args.out, args.img)
        print(markdown_table(document["summary"]))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
