"""The viser control panel: GUI handles only (no logic; :mod:`inspector.controller` wires them)."""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import viser

from inspector.prediction import POLICIES
from inspector.session import STRATEGIES

__all__ = ["COLOUR_BY_FIXED", "PanelHandles", "build_panel", "selection_text", "summary_markdown"]

COLOUR_BY_FIXED = ("selected / rejected", "verdict")


@dataclass
class PanelHandles:
    """Every GUI handle of the panel (names start ``gui_``)."""

    gui_path: Any
    gui_recent: Any
    gui_open: Any
    gui_status: Any
    gui_progress: Any
    gui_summary: Any
    gui_retention: Any
    gui_keep: Any
    gui_selection: Any
    gui_strategy: Any
    gui_colour_by: Any
    gui_episode: Any
    gui_episode_info: Any
    gui_episode_folder: Any
    gui_policy: Any
    gui_prediction: Any
    gui_rerun_audit: Any
    gui_export_path: Any
    gui_export_coreset: Any
    gui_export_dir: Any
    gui_export_dataset: Any
    gui_viewer_link: Any


def viewer_link_html(viewer_url: str | None) -> str:
    """HTML of the link to the Rerun view (or why there is none)."""
    if not viewer_url:
        return "<p style='font-size:0.85em'>Rerun: streaming to an external viewer.</p>"
    return (
        f"<p><a id='calibra-rerun-link' href='{viewer_url}' target='_blank' "
        f"rel='noopener'>Open the Rerun view ↗</a></p>"
    )


def build_panel(
    server: viser.ViserServer,
    *,
    path: str,
    recent: list[str],
    viewer_url: str | None,
    export_dir: str,
) -> PanelHandles:
    """Add the panel's folders and inputs to ``server.gui``; returns the handles."""
    gui = server.gui
    gui.configure_theme(
        control_width="large", dark_mode=False, show_logo=False, show_share_button=False
    )
    with gui.add_folder("Dataset"):
        gui_path = gui.add_text("Path", initial_value=path)
        gui_recent = gui.add_dropdown(
            "Recent", options=recent or ["(none)"], initial_value=(recent or ["(none)"])[0]
        )
        gui_open = gui.add_button("Open", icon=viser.Icon.FOLDER_OPEN)
        gui_rerun_audit = gui.add_button("Re-run audit", icon=viser.Icon.REFRESH)
        gui_progress = gui.add_progress_bar(0.0, animated=False)
        gui_status = gui.add_markdown("")
        gui_viewer_link = gui.add_html(viewer_link_html(viewer_url))
    with gui.add_folder("Audit summary"):
        gui_summary = gui.add_markdown("_no dataset open_")
    with gui.add_folder("Coreset"):
        gui_strategy = gui.add_dropdown("Strategy", options=STRATEGIES, initial_value="calibra")
        gui_retention = gui.add_slider("Retention %", min=1, max=100, step=1, initial_value=30)
        gui_keep = gui.add_text("Keep (0.3 or 120)", initial_value="")
        gui_selection = gui.add_markdown("")
        gui_colour_by = gui.add_dropdown(
            "Colour by", options=COLOUR_BY_FIXED, initial_value=COLOUR_BY_FIXED[0]
        )
    with gui.add_folder("Episode") as gui_episode_folder:
        gui_episode = gui.add_number("Episode index", initial_value=0, step=1)
        gui_episode_info = gui.add_markdown("")
    with gui.add_folder("Predicted score"):
        gui_policy = gui.add_dropdown("Policy", options=POLICIES, initial_value=POLICIES[0])
        gui_prediction = gui.add_markdown("")
    with gui.add_folder("Export"):
        gui_export_path = gui.add_text(
            "Coreset file (.json/.csv)", initial_value=f"{export_dir}/coreset.json"
        )
        gui_export_coreset = gui.add_button("Export coreset", icon=viser.Icon.FILE_EXPORT)
        gui_export_dir = gui.add_text(
            "Filtered dataset dir", initial_value=f"{export_dir}/coreset_dataset"
        )
        gui_export_dataset = gui.add_button("Export filtered dataset", icon=viser.Icon.DATABASE)
    return PanelHandles(**{k: v for k, v in locals().items() if k.startswith("gui_")})


def summary_markdown(report: Any, *, n_top_flags: int = 5) -> str:
    """Episodes, PASS/WARN/FAIL counts and the most common flags of a report."""
    counts = report.verdict_counts()
    lines = [
        f"**{len(report.episodes)} episodes** · PASS {counts['PASS']} · "
        f"WARN {counts['WARN']} · FAIL {counts['FAIL']}",
    ]
    flags = list(report.flag_counts().items())[:n_top_flags]
    lines += [f"- {kind}: {n} episode{'' if n == 1 else 's'}" for kind, n in flags] or [
        "- no flags"
    ]
    lines += [f"- ⚠ {w}" for w in report.dataset.get("warnings", [])[:3]]
    return "\n".join(lines)


def selection_text(counts: dict[str, int], n_episodes: int, planner_error: str) -> str:
    """The selection count line under the retention controls."""
    if planner_error:
        return f"_{planner_error}_"
    return (
        f"**Selected {counts['selected']} of {n_episodes}** · rejected by filter "
        f"{counts['filtered']} · not selected {counts['not_selected']}"
    )
