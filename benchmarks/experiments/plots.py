"""PNG plots of the experiment summary (matplotlib, Agg backend; no display needed)."""

from __future__ import annotations

from pathlib import Path

import numpy as np

METHOD_ORDER = (
    "full",
    "calibra",
    "diversity",
    "kcenter",
    "facility-location",
    "herding",
    "quality",
)


def _errorbar(cell: dict, scale: float = 1.0) -> tuple[float, list[float]]:
    mean = scale * cell["mean"]
    lo, hi = (scale * v for v in cell["ci95_bootstrap"])
    return mean, [mean - lo, hi - mean]


def _table1_plot(summary: dict, path: Path, variant: str) -> None:
    import matplotlib.pyplot as plt

    rows = [r for r in summary["table1"] if r["variant"] == variant and r["dataset"] == "pooled"]
    if not rows:
        return
    groups = sorted({(r["policy"], r["schedule"]) for r in rows})
    methods = [m for m in METHOD_ORDER if any(r["method"] == m for r in rows)]
    fig, ax = plt.subplots(figsize=(10, 4.2))
    width = 0.8 / len(groups)
    for g, (policy, schedule) in enumerate(groups):
        cells = {
            r["method"]: r["improvement_pct"]
            for r in rows
            if (r["policy"], r["schedule"]) == (policy, schedule)
        }
        means, errors = zip(*[_errorbar(cells[m]) for m in methods], strict=True)
        x = np.arange(len(methods)) + (g - (len(groups) - 1) / 2) * width
        ax.bar(x, means, width, yerr=np.array(errors).T, capsize=2, label=f"{policy} / {schedule}")
    ax.axhline(0.0, color="black", linewidth=0.8)
    low, high = ax.get_ylim()
    ax.set_ylim(max(low, -100.0), high)  # a few very negative bars would flatten the rest
    ax.set_xticks(np.arange(len(methods)), methods)
    ax.set_ylabel("held-out MSE improvement over Random (%)\n(axis cut at -100)")
    ax.set_title(f"Table 1 ({variant}), pooled over datasets and seeds, 95 % bootstrap CI")
    ax.legend(fontsize=7, ncol=2)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)


def _sweep_plot(summary: dict, path: Path) -> None:
    import matplotlib.pyplot as plt

    rows = summary["sweep"]
    if not rows:
        return
    panels = sorted({(r["variant"], r["schedule"]) for r in rows})
    fig, axes = plt.subplots(1, len(panels), figsize=(4.2 * len(panels), 3.8), squeeze=False)
    for ax, (variant, schedule) in zip(axes[0], panels, strict=True):
        for method in sorted({r["method"] for r in rows}):
            cells = sorted(
                (
                    r
                    for r in rows
                    if (r["variant"], r["schedule"], r["method"]) == (variant, schedule, method)
                ),
                key=lambda r: r["keep"],
            )
            keeps = [100 * r["keep"] for r in cells]
            means = [r["improvement_pct"]["mean"] for r in cells]
            lo = [r["improvement_pct"]["ci95_bootstrap"][0] for r in cells]
            hi = [r["improvement_pct"]["ci95_bootstrap"][1] for r in cells]
            ax.plot(keeps, means, marker="o", label=method)
            ax.fill_between(keeps, lo, hi, alpha=0.15)
        ax.axhline(0.0, color="black", linewidth=0.8)
        ax.set_xscale("log")
        ax.set_xticks([5, 10, 25, 50], ["5", "10", "25", "50"])
        ax.minorticks_off()
        ax.set_xlabel("retention (%)")
        ax.set_title(f"{variant} / {schedule}", fontsize=9)
    axes[0][0].set_ylabel("BC-MLP MSE improvement over Random (%)")
    axes[0][-1].legend(fontsize=7)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)


def _synthetic_plot(summary: dict, path: Path) -> None:
    import matplotlib.pyplot as plt

    rows = summary["synthetic"]
    if not rows:
        return
    schedules = sorted({r["schedule"] for r in rows})
    fig, axes = plt.subplots(1, len(schedules), figsize=(5.5 * len(schedules), 3.6), squeeze=False)
    for ax, schedule in zip(axes[0], schedules, strict=True):
        cells = [r for r in rows if r["schedule"] == schedule]
        labels = [f"{r['method']}\n{100 * r['keep']:.0f}%" for r in cells]
        means, errors = zip(*[_errorbar(r["success_rate"], 100.0) for r in cells], strict=True)
        ax.bar(np.arange(len(cells)), means, yerr=np.array(errors).T, capsize=3, color="tab:green")
        ax.set_xticks(np.arange(len(cells)), labels, fontsize=7)
        ax.set_ylim(0, 105)
        ax.set_ylabel("closed-loop success (%)")
        ax.set_title(f"synthetic tracking, {schedule}", fontsize=9)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)


def _length_plot(summary: dict, path: Path) -> None:
    import matplotlib.pyplot as plt

    rows = [r for r in summary["table1"] if r["variant"] == "clean" and r["dataset"] != "pooled"
            and r["schedule"] == "fixed_steps" and r.get("length_selection_corr") is not None]  # fmt: skip
    if not rows:
        return
    policy = rows[0]["policy"]
    rows = [r for r in rows if r["policy"] == policy]
    datasets = sorted({r["dataset"] for r in rows})
    methods = [m for m in METHOD_ORDER if m != "full" and any(r["method"] == m for r in rows)]
    fig, ax = plt.subplots(figsize=(9, 3.6))
    width = 0.8 / len(datasets)
    for d, dataset in enumerate(datasets):
        cells = {r["method"]: r["length_selection_corr"] for r in rows if r["dataset"] == dataset}
        x = np.arange(len(methods)) + (d - (len(datasets) - 1) / 2) * width
        ax.bar(x, [cells.get(m, np.nan) for m in methods], width, label=dataset)
    ax.axhline(0.0, color="black", linewidth=0.8)
    ax.set_xticks(np.arange(len(methods)), methods)
    ax.set_ylabel("corr(selected, episode length)")
    ax.set_title("Length bias of each selection at 30 % (mean over seeds)")
    ax.legend(fontsize=7)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)


def write_plots(results: dict, summary: dict, img_dir: Path, *, prefix: str) -> list[Path]:
    """Write every plot for ``summary`` into ``img_dir``; the paths written."""
    import matplotlib

    matplotlib.use("Agg")
    img_dir.mkdir(parents=True, exist_ok=True)
    written = []
    plots = [("table1", lambda p: _table1_plot(summary, p, "clean")),
             ("table1_faults", lambda p: _table1_plot(summary, p, "faults")),
             ("table1_length_matched", lambda p: _table1_plot(summary, p, "length_matched")),
             ("sweep", lambda p: _sweep_plot(summary, p)),
             ("synthetic", lambda p: _synthetic_plot(summary, p)),
             ("length_bias", lambda p: _length_plot(summary, p))]  # fmt: skip
    for name, draw in plots:
        path = img_dir / f"{prefix}_{name}.png"
        draw(path)
        if path.exists():
            written.append(path)
    return written
