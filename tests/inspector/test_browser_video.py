"""Headless Chromium: the Rerun web viewer decodes the demo's camera and shows a frame.

The recording is what ``calibra inspect`` sends for one episode (traces, camera, embedding),
streamed to a real ``rerun --serve-web`` child; the viewer decodes the AV1 asset itself
(WebCodecs). A decoded frame is recognised by the demo camera's teal background
(``assets/demo_camera.BACKGROUND_RGB``), a colour nothing else in the viewer uses: a blank or
still-loading video view has none of it. Waits poll for a condition (no fixed sleeps).
"""

from __future__ import annotations

import io
import os
import time
from pathlib import Path

import numpy as np
import pytest

from inspector.ports import free_port

pytestmark = pytest.mark.browser

CHROMIUM = "/usr/bin/chromium"
ASSETS = Path(__file__).resolve().parents[2] / "assets"
TEAL = np.array((20, 120, 130))  # assets/demo_camera.BACKGROUND_RGB
# the camera view is ~190 000 px at 1600×1000; a decoded 4:3 frame fills well over 5 % of it
MIN_TEAL_PIXELS = 5_000


def teal_pixels(png: bytes) -> int:
    """Pixels of a screenshot within a small colour distance of the demo camera's background."""
    from PIL import Image

    rgb = np.asarray(Image.open(io.BytesIO(png)).convert("RGB"), dtype=np.int32)
    return int((np.abs(rgb - TEAL).sum(axis=-1) < 45).sum())


def wait_for_frame(page, *, timeout_s: float) -> tuple[int, float]:
    """Poll screenshots until the video view shows a decoded frame; (teal pixels, seconds)."""
    started = time.perf_counter()
    count = 0
    while time.perf_counter() - started < timeout_s:
        count = teal_pixels(page.screenshot(timeout=60_000))
        if count >= MIN_TEAL_PIXELS:
            break
        page.wait_for_timeout(1_000)
    return count, time.perf_counter() - started


@pytest.fixture
def viewer_with_demo_episode(tmp_path):
    if not Path(CHROMIUM).exists():
        pytest.skip(f"Chromium is missing at {CHROMIUM} (apt-get install -y chromium)")
    pytest.importorskip("playwright.sync_api", reason="python playwright is not installed")
    pytest.importorskip("PIL", reason="pillow is not installed (pip install pillow)")
    from calibra_engine.coreset.plan import plan_coreset
    from inspector import draw
    from inspector.session import open_session
    from inspector.viewer import new_recording, start_rerun_server

    web_port = free_port()
    grpc_port = free_port()
    server = start_rerun_server(host="127.0.0.1", grpc_port=grpc_port, web_port=web_port)
    rec = new_recording()
    try:
        server.connect(rec)
        session = open_session(ASSETS / "demo", planner=plan_coreset)
        draw.draw_session(rec, session)
        position = session.batch.position_of(7)
        videos = draw.episode_videos(session)
        notes = draw.log_episode(rec, session, position, videos)
        assert notes == {}  # the demo's camera is there for every episode
        draw.draw_episode(rec, session, position, notes, videos=videos)
        rec.flush()
        yield server.viewer_url
    finally:
        rec.disconnect()
        server.close()


def test_video_view_shows_a_decoded_frame(viewer_with_demo_episode, tmp_path):
    from playwright.sync_api import sync_playwright

    with sync_playwright() as pw:
        browser = pw.chromium.launch(
            executable_path=CHROMIUM, headless=True, args=["--no-sandbox", "--disable-gpu"]
        )
        try:
            page = browser.new_page(viewport={"width": 1600, "height": 1000})
            page.goto(viewer_with_demo_episode, timeout=60_000)
            page.locator("canvas").first.wait_for(timeout=60_000)
            count, _ = wait_for_frame(page, timeout_s=120)
            shots = os.environ.get("CALIBRA_SCREENSHOTS")
            if shots:
                Path(shots).mkdir(parents=True, exist_ok=True)
                page.screenshot(path=str(Path(shots) / "inspector_rerun_demo.png"))
        finally:
            browser.close()
    assert count >= MIN_TEAL_PIXELS, f"no decoded camera frame: {count} teal pixels"
