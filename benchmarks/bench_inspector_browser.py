"""Open G1 → first traces and first camera frame visible in headless Chromium, in seconds.

Run: ``python -m benchmarks.bench_inspector --browser`` (or this module;
``python -m benchmarks.bench_inspector_browser --screenshots docs/img`` writes the docs'
Rerun screenshots the same way). What ``calibra
inspect`` does for one episode, timed from the start: load, audit and plan the shared G1
set (100 episodes, 26-D), start the ``rerun --serve-web`` child, log the session and
episode 28 (it has its camera file), then open the viewer in headless Chromium and poll
screenshots until (a) the trace plots are drawn (pixels of the first trace colour) and (b)
the camera view shows a decoded frame (the view's centre is no longer the flat viewer
background: a real picture has many distinct colours). Polls every 0.5 s; no fixed waits.
"""

from __future__ import annotations

import io
import os
import sys
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

DATA_DIR = Path(
    os.environ.get("CALIBRA_DATA_DIR", Path(__file__).resolve().parents[2] / "shared" / "datasets")
)
G1 = DATA_DIR / "g1_inspire_lerobot"
CHROMIUM = "/usr/bin/chromium"
VIEWPORT = {"width": 1600, "height": 1000}
# the camera view's centre at this viewport with the inspector layout (video row on top of
# the left column): x 420–820, y 90–250 px
CAMERA_BOX = (slice(90, 250), slice(420, 820))


def _rgb(png: bytes) -> np.ndarray:
    from PIL import Image

    return np.asarray(Image.open(io.BytesIO(png)).convert("RGB"), dtype=np.int32)


def traces_drawn(rgb: np.ndarray) -> bool:
    """At least 3,000 pixels in the trace colours (Tableau's first eight) anywhere."""
    from inspector.traces import TRACE_PALETTE

    palette = TRACE_PALETTE.astype(np.int32)
    near = np.abs(rgb[:, :, None, :] - palette[None, None]).sum(-1).min(-1) < 40
    return int(near.sum()) >= 3_000


def frame_drawn(rgb: np.ndarray) -> bool:
    """The camera box holds a picture: over 200 distinct (quantized) colours."""
    box = rgb[CAMERA_BOX] // 8
    return np.unique(box.reshape(-1, 3), axis=0).shape[0] > 200


def open_in_browser(
    path: Path, episode: int, *, want_frame: bool, shot: Path | None = None,
    timeout_s: float = 240.0,
) -> dict[str, float]:  # fmt: skip
    """Open ``path`` on ``episode`` as the inspector logs it; seconds until each mark.

    Marks: ``audit`` (load + audit + plan), ``logged`` (every view sent), ``viewer`` (the
    viewer's canvas exists), ``traces`` and, with ``want_frame``, ``frame`` (first visible in
    headless Chromium). ``shot`` saves the
    last screenshot.
    """
    from playwright.sync_api import sync_playwright

    from calibra_engine.coreset.plan import plan_coreset
    from inspector import draw
    from inspector.ports import free_port
    from inspector.session import open_session
    from inspector.viewer import new_recording, start_rerun_server

    t0 = time.perf_counter()
    session = open_session(path, planner=plan_coreset)
    marks = {"audit": time.perf_counter() - t0}
    server = start_rerun_server(host="127.0.0.1", grpc_port=free_port(), web_port=free_port())
    rec = new_recording()
    wanted = {"traces", "frame"} if want_frame else {"traces"}
    try:
        server.connect(rec)
        draw.draw_session(rec, session)
        notes = draw.draw_embedding(rec, _NoCloud(), session, "selected / rejected")
        position = session.batch.position_of(episode)
        videos = draw.episode_videos(session)
        notes.update(draw.log_episode(rec, session, position, videos))
        draw.draw_episode(rec, session, position, notes, videos=videos)
        rec.flush()
        marks["logged"] = time.perf_counter() - t0
        with sync_playwright() as pw:
            browser = pw.chromium.launch(
                executable_path=CHROMIUM, headless=True, args=["--no-sandbox", "--disable-gpu"]
            )
            page = browser.new_page(viewport=VIEWPORT)
            page.goto(server.viewer_url, timeout=60_000)
            page.locator("canvas").first.wait_for(timeout=120_000)
            marks["viewer"] = time.perf_counter() - t0  # the web viewer itself is up
            while time.perf_counter() - t0 < timeout_s and not wanted <= set(marks):
                rgb = _rgb(page.screenshot(timeout=60_000))
                now = time.perf_counter() - t0
                if "traces" not in marks and traces_drawn(rgb):
                    marks["traces"] = now
                if want_frame and "frame" not in marks and frame_drawn(rgb):
                    marks["frame"] = now
                page.wait_for_timeout(500)
            if shot is not None:
                page.wait_for_timeout(2_000)  # let the legends and labels settle
                page.screenshot(path=str(shot))
            browser.close()
    finally:
        rec.disconnect()
        server.close()
    return marks


def bench_open_g1_browser(path: Path = G1, episode: int = 28) -> None:
    """Print seconds from start to data logged, traces visible and first camera frame."""
    if not path.exists() or not Path(CHROMIUM).exists():
        print(f"open G1 in Chromium: skipped ({path} or {CHROMIUM} missing)")
        return
    marks = open_in_browser(path, episode, want_frame=True)
    shown = ", ".join(f"{k} {v:.1f} s" for k, v in marks.items())
    print(f"open G1 → episode {episode} with its camera in headless Chromium: {shown}")


def screenshots(out_dir: Path, only: list[str] | None = None) -> None:
    """The docs' Rerun screenshots: demo, G1 with and without a video file, Piper."""
    out_dir.mkdir(parents=True, exist_ok=True)
    demo = Path(__file__).resolve().parents[1] / "assets" / "demo"
    for name, path, episode, frame in (
        ("inspector_rerun_demo.png", demo, 7, True),
        ("inspector_rerun_g1_video.png", G1, 28, True),
        ("inspector_rerun_g1_no_video.png", G1, 0, False),
        ("inspector_rerun_piper.png", DATA_DIR / "piper_act_pickplace" / "dataset", 3, False),
    ):
        if path.exists() and (only is None or name in only):
            marks = open_in_browser(path, episode, want_frame=frame, shot=out_dir / name)
            print(name, {k: round(v, 1) for k, v in marks.items()})


class _NoCloud:
    """Stands in for the panel's viser scene (not part of this measurement)."""

    def show(self, *_args: object) -> None:
        """Nothing to draw."""

    def recolor(self, *_args: object) -> None:
        """Nothing to recolour."""


if __name__ == "__main__":
    if "--screenshots" in sys.argv:
        at = sys.argv.index("--screenshots")
        screenshots(Path(sys.argv[at + 1]), sys.argv[at + 2 :] or None)
    else:
        bench_open_g1_browser()
