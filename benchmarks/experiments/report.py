"""Summaries of raw experiment records: paired improvements over Random, and Markdown tables.

``python -m benchmarks.experiments.report results/experiments_full.json`` re-renders the
summary JSON and tables from a committed raw file without training anything.
"""

from __future__ import annotations

import argparse
import json
from collections import defaultdict
from pathlib import Path

import numpy as np

from benchmarks.experiments import stats

BASELINE = "random"


def _index(records: list[dict], experiment: str) -> dict:
    """(variant, dataset, policy, schedule, keep, method) -> {seed: record}."""
    table = defaultdict(dict)
    for r in records:
        if r["experiment"] == experiment:
            key = (r["variant"], r["dataset"], r["policy"], r["schedule"], r["keep"], r["method"])
            table[key][r["seed"]] = r
    return table


def _paired(table: dict, key: tuple, base_key: tuple, value: str) -> tuple[list, list]:
    method, base = table.get(key, {}), table.get(base_key, {})
    seeds = sorted(set(method) & set(base))
    return [method[s][value] for s in seeds], [base[s][value] for s in seeds]


def _table1(records: list[dict]) -> list[dict]:
    table = _index(records, "table1")
    rows = []
    groups = sorted({(k[0], k[2], k[3]) for k in table})
    for variant, policy, schedule in groups:
        keys = [k for k in table if k[:1] == (variant,) and k[2:4] == (policy, schedule)]
        datasets = sorted({k[1] for k in keys})
        methods = sorted({(k[5], k[4]) for k in keys}, key=lambda m: m[0])
        for method, keep in methods:
            if method == BASELINE:
                continue
            pooled_m, pooled_b = [], []
            for dataset in datasets:
                base_keep = next(k[4] for k in keys if k[1] == dataset and k[5] == BASELINE)
                m, b = _paired(
                    table,
                    (variant, dataset, policy, schedule, keep, method),
                    (variant, dataset, policy, schedule, base_keep, BASELINE),
                    "heldout_mse",
                )
                pooled_m += m
                pooled_b += b
                rows.append(_row(variant, dataset, policy, schedule, method, m, b, table, keep))
            rows.append(_row(variant, "pooled", policy, schedule, method, pooled_m, pooled_b))
    return rows


def _row(variant, dataset, policy, schedule, method, m, b, table=None, keep=None) -> dict:
    row = {"variant": variant, "dataset": dataset, "policy": policy, "schedule": schedule,
           "method": method, "mean_mse": float(np.mean(m)) if m else None,
           "random_mse": float(np.mean(b)) if b else None,
           "improvement_pct": stats.paired_improvement(np.array(m), np.array(b))}  # fmt: skip
    if table is not None:
        seeds = table[(variant, dataset, policy, schedule, keep, method)]
        row["compute_saved"] = float(np.mean([r["compute_saved"] for r in seeds.values()]))
        corr = np.array([np.nan if r["length_selection_corr"] is None else r["length_selection_corr"]
                         for r in seeds.values()], dtype=np.float64)  # fmt: skip
        row["length_selection_corr"] = float(np.nanmean(corr)) if np.isfinite(corr).any() else None
        row["n_faulty_selected"] = float(np.mean([r["n_faulty_selected"] for r in seeds.values()]))
    return row


def _selections(records: list[dict]) -> list[dict]:
    """Per (variant, dataset, method) at Table 1's retention: length bias, faults kept, saving.

    Read from the BC-MLP fixed-epochs records (selection does not depend on the policy).
    """
    groups = defaultdict(list)
    for r in records:
        if (r["experiment"], r["policy"], r["schedule"]) == ("table1", "bc_mlp", "fixed_epochs"):
            groups[(r["variant"], r["dataset"], r["method"])].append(r)
    rows = []
    for (variant, dataset, method), seeds in sorted(groups.items()):
        corr = np.array([np.nan if r["length_selection_corr"] is None else r["length_selection_corr"]
                         for r in seeds], dtype=np.float64)  # fmt: skip
        rows.append({"variant": variant, "dataset": dataset, "method": method,
                     "length_selection_corr": float(np.nanmean(corr)) if np.isfinite(corr).any() else None,
                     "n_faulty_selected": float(np.mean([r["n_faulty_selected"] for r in seeds])),
                     "n_selected_episodes": float(np.mean([r["n_selected_episodes"] for r in seeds])),
                     "compute_saved": float(np.mean([r["compute_saved"] for r in seeds]))})  # fmt: skip
    return rows


def _sweep(records: list[dict]) -> list[dict]:
    table = _index(records, "sweep")
    rows = []
    for key in sorted(table, key=lambda k: (k[0], k[1], k[3], k[4], k[5])):
        variant, dataset, policy, schedule, keep, method = key
        if method == BASELINE:
            continue
        m, b = _paired(table, key, (*key[:5], BASELINE), "heldout_mse")
        row = _row(variant, dataset, policy, schedule, method, m, b)
        row["keep"] = keep
        row["n_faulty_selected"] = float(
            np.mean([r["n_faulty_selected"] for r in table[key].values()])
        )
        rows.append(row)
    return rows


def _synthetic(records: list[dict]) -> list[dict]:
    table = _index(records, "synthetic")
    rows = []
    for key in sorted(table, key=lambda k: (k[3], -k[4], k[5])):
        _, _, _, schedule, keep, method = key
        seeds = table[key]
        success = [seeds[s]["success_rate"] for s in sorted(seeds)]
        row = {"schedule": schedule, "method": method, "keep": keep,
               "success_rate": stats.mean_ci(np.array(success)),
               "compute_saved": float(np.mean([r["compute_saved"] for r in seeds.values()]))}  # fmt: skip
        for kind in ("clean", "duplicate", "corrupted"):
            row[f"n_{kind}_selected"] = float(
                np.mean([r[f"n_{kind}_selected"] for r in seeds.values()])
            )
        base_key = (*key[:4], keep, BASELINE)
        if method != BASELINE and base_key in table:
            m, b = _paired(table, key, base_key, "success_rate")
            row["vs_random_same_keep"] = stats.paired_difference(np.array(m), np.array(b))
        full_key = (*key[:4], 1.0, "full")
        if method != "full" and full_key in table:
            m, b = _paired(table, key, full_key, "success_rate")
            row["vs_full"] = stats.paired_difference(np.array(m), np.array(b))
        rows.append(row)
    return rows


def dump_json(document: object) -> str:
    """Strict JSON text of ``document`` with NaN/inf written as ``null``."""

    def clean(value: object) -> object:
        if isinstance(value, float) and not np.isfinite(value):
            return None
        if isinstance(value, dict):
            return {k: clean(v) for k, v in value.items()}
        if isinstance(value, list | tuple):
            return [clean(v) for v in value]
        return value

    return json.dumps(clean(document), indent=1, allow_nan=False) + "\n"


def summarize(results: dict) -> dict:
    """Summary document: ``table1``, ``sweep`` and ``synthetic`` rows (see docs/experiments.md)."""
    records = results["records"]
    return {
        "schema_version": results["schema_version"],
        "config_name": results["config_name"],
        "created_utc": results["created_utc"],
        "machine": results["machine"],
        "wall_s": results["wall_s"],
        "table1": _table1(records),
        "selections": _selections(records),
        "sweep": _sweep(records),
        "synthetic": _synthetic(records),
    }


def _ci(summary: dict, scale: float = 1.0, digits: int = 1, sign: str = "+") -> str:
    lo, hi = summary["ci95_bootstrap"]
    return f"{scale * summary['mean']:{sign}.{digits}f} [{scale * lo:{sign}.{digits}f}, {scale * hi:{sign}.{digits}f}]"


def render_markdown(summary: dict) -> str:
    """Markdown tables of a summary (improvement % over Random, 95 % bootstrap CI over seeds)."""
    lines = [f"<!-- generated by benchmarks.experiments.report from config '{summary['config_name']}' "
             f"({summary['created_utc']}) -->", ""]  # fmt: skip
    for variant in ("clean", "faults", "length_matched"):
        rows = [r for r in summary["table1"] if r["variant"] == variant]
        if not rows:
            continue
        lines += [f"### Table 1 ({variant}): held-out MSE improvement over Random, % (95 % CI)", ""]
        lines += ["| dataset | policy | schedule | " + " | ".join(_methods(rows)) + " |"]
        lines += ["|---" * (3 + len(_methods(rows))) + "|"]
        for dataset, policy, schedule in sorted(
            {(r["dataset"], r["policy"], r["schedule"]) for r in rows}
        ):
            cells = {
                r["method"]: r
                for r in rows
                if (r["dataset"], r["policy"], r["schedule"]) == (dataset, policy, schedule)
            }
            lines.append(f"| {dataset} | {policy} | {schedule} | "
                         + " | ".join(_ci(cells[m]["improvement_pct"]) if m in cells else "" for m in _methods(rows)) + " |")  # fmt: skip
        lines.append("")
    lines += _render_selections(summary.get("selections", []))
    lines += _render_sweep(summary["sweep"]) + _render_synthetic(summary["synthetic"])
    return "\n".join(lines) + "\n"


def _methods(rows: list[dict]) -> list[str]:
    return sorted({r["method"] for r in rows})


def _render_selections(rows: list[dict]) -> list[str]:
    if not rows:
        return []
    lines = ["### Selections at Table 1's retention (mean over seeds)", ""]
    lines += ["| variant | dataset | method | episodes | corr(selected, length) | faulty kept | "
              "compute saved (fixed epochs) |", "|---|---|---|---|---|---|---|"]  # fmt: skip
    for r in rows:
        corr = "n/a" if r["length_selection_corr"] is None else f"{r['length_selection_corr']:+.2f}"
        lines.append(f"| {r['variant']} | {r['dataset']} | {r['method']} | {r['n_selected_episodes']:.1f} | "
                     f"{corr} | {r['n_faulty_selected']:.1f} | {100 * r['compute_saved']:.1f}% |")  # fmt: skip
    return [*lines, ""]


def _render_sweep(rows: list[dict]) -> list[str]:
    if not rows:
        return []
    lines = ["### Retention sweep (BC-MLP): improvement over Random, % (95 % CI; p paired t)", ""]
    lines += [
        "| variant | schedule | keep | method | improvement | p |",
        "|---|---|---|---|---|---|",
    ]
    for r in rows:
        lines.append(f"| {r['variant']} | {r['schedule']} | {r['keep']:g} | {r['method']} | "
                     f"{_ci(r['improvement_pct'])} | {r['improvement_pct']['p_value_t']:.3f} |")  # fmt: skip
    return [*lines, ""]


def _render_synthetic(rows: list[dict]) -> list[str]:
    if not rows:
        return []
    lines = ["### Table 2 (synthetic tracking): success rate, % (95 % CI over seeds)", ""]
    lines += ["| schedule | condition | success | vs Random (same keep), pp | compute saved | corrupted / duplicates selected |",
              "|---|---|---|---|---|---|"]  # fmt: skip
    for r in rows:
        versus = _ci(r["vs_random_same_keep"], 100.0) if "vs_random_same_keep" in r else ""
        lines.append(f"| {r['schedule']} | {r['method']} {100 * r['keep']:.0f}% | "
                     f"{_ci(r['success_rate'], 100.0, sign='')} | {versus} | {100 * r['compute_saved']:.0f}% | "
                     f"{r['n_corrupted_selected']:.1f} / {r['n_duplicate_selected']:.1f} |")  # fmt: skip
    return [*lines, ""]


def main(argv: list[str] | None = None) -> int:
    """Re-render ``<raw>_summary.json`` and ``<raw>_tables.md`` from a raw results file."""
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("raw", type=Path)
    args = parser.parse_args(argv)
    summary = summarize(json.loads(args.raw.read_text()))
    stem = args.raw.with_suffix("")
    Path(f"{stem}_summary.json").write_text(dump_json(summary))
    Path(f"{stem}_tables.md").write_text(render_markdown(summary))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
