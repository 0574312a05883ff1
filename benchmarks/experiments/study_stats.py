"""Statistics, table and plot of the predictor study: Spearman rho with a bootstrap CI."""

from __future__ import annotations

from pathlib import Path

import numpy as np
from numpy.typing import NDArray

N_RESAMPLES = 5000


def spearman_ci(score: NDArray[np.float64], outcome: NDArray[np.float64], *, seed: int = 0) -> dict:
    """Spearman rho of ``score`` with ``outcome``, 95% percentile-bootstrap CI and two-sided p.

    Parameters
    ----------
    score, outcome : ndarray of shape (n,)
        Paired values, one per dataset.
    seed : int, default=0
        Bootstrap generator seed (datasets resampled with replacement, ``N_RESAMPLES`` times;
        resamples where either side is constant have no rho and are skipped).

    Returns
    -------
    dict
        ``rho``, ``ci95`` [lo, hi], ``p_value`` (scipy's t approximation), ``n``; rho and p
        are NaN when either side is constant (e.g. every score 100).
    """
    from scipy import stats

    score = np.asarray(score, dtype=np.float64)
    outcome = np.asarray(outcome, dtype=np.float64)
    n = score.size
    nan = float("nan")
    if n < 3 or np.ptp(score) == 0 or np.ptp(outcome) == 0:
        return {"rho": nan, "ci95": [nan, nan], "p_value": nan, "n": n}
    result = stats.spearmanr(score, outcome)
    rng = np.random.default_rng(seed)
    index = rng.integers(0, n, size=(N_RESAMPLES, n))
    x, y = score[index], outcome[index]
    ok = (np.ptp(x, axis=1) > 0) & (np.ptp(y, axis=1) > 0)
    rx = stats.rankdata(x[ok], axis=1)
    ry = stats.rankdata(y[ok], axis=1)
    rx -= rx.mean(axis=1, keepdims=True)
    ry -= ry.mean(axis=1, keepdims=True)
    rho = (rx * ry).sum(1) / np.sqrt((rx**2).sum(1) * (ry**2).sum(1))
    lo, hi = np.percentile(rho, [2.5, 97.5])
    return {
        "rho": float(result.statistic),
        "ci95": [float(lo), float(hi)],
        "p_value": float(result.pvalue),
        "n": n,
    }


def _cell(stat: dict | None) -> str:
    if stat is None:
        return "–"
    if not np.isfinite(stat["rho"]):
        return "undefined (constant)"
    lo, hi = stat["ci95"]
    return f"{stat['rho']:+.2f} [{lo:+.2f}, {hi:+.2f}], p = {stat['p_value']:.3g}"


def markdown_table(summary: list[dict]) -> str:
    """The study table: rho [CI], p, MAE per policy family and subset, before/after."""
    lines = [
        "| policy | datasets | n | rho before calibrate [95% CI], p | MAE before | "
        "rho after LOO calibrate [95% CI], p | MAE after |",
        "|---|---|---|---|---|---|---|",
    ]
    for row in summary:
        after_mae = row.get("mae_after_loo")
        lines.append(
            f"| {row['policy']} | {row['subset']} | {row['n']} | {_cell(row['before'])} | "
            f"{row['mae_before']:.1f} | {_cell(row.get('after_loo'))} | "
            f"{'–' if after_mae is None else f'{after_mae:.1f}'} |"
        )
    return "\n".join(lines)


def plot_study(document: dict, path: Path) -> None:
    """One panel per policy: predicted score (before, and after LOO) vs measured outcome."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    policies = sorted({r["policy"] for r in document["summary"]})
    fig, axes = plt.subplots(1, len(policies), figsize=(4.2 * len(policies), 3.6), squeeze=False)
    sources = {d["name"]: d["source"] for d in document["datasets"]}
    for ax, policy in zip(axes[0], policies, strict=True):
        names = [
            n for n in document["scores"] if f"{n}|{_train_name(policy)}" in document["success"]
        ]
        x = [document["scores"][n][policy]["heuristic_score"] for n in names]
        y = [document["success"][f"{n}|{_train_name(policy)}"] for n in names]
        colors = ["tab:blue" if sources[n] == "synthetic" else "tab:orange" for n in names]
        ax.scatter(x, y, c=colors, s=18)
        row = next(r for r in document["summary"] if r["policy"] == policy and r["subset"] == "all")
        stat = row["before"]
        lo, hi = stat["ci95"]
        ax.set_title(
            f"{policy}: rho {stat['rho']:+.2f} [{lo:+.2f}, {hi:+.2f}], n {stat['n']}", fontsize=9
        )
        ax.set_xlabel("predicted score (default weights)")
        ax.set_ylabel("success (synthetic: blue) / proxy (real: orange)")
    fig.tight_layout()
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, dpi=110)
    plt.close(fig)


def _train_name(policy: str) -> str:
    return policy.replace("-", "_")
