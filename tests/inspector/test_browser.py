"""End to end: ``calibra inspect`` on the demo, driven in headless Chromium.

Set ``CALIBRA_SCREENSHOTS=docs/img`` to keep the screenshots (docs/inspector.md uses them).
"""

from __future__ import annotations

import os
import re
import shutil
import signal
import subprocess
import sys
from pathlib import Path

import pytest

from inspector.ports import free_port, wait_for_port

pytestmark = pytest.mark.browser

CHROMIUM = "/usr/bin/chromium"
CHROMIUM_ARGS = [
    "--no-sandbox",
    "--disable-gpu",
    "--disable-background-networking",
    "--disable-component-update",
    "--disable-sync",
    "--no-first-run",
]
SELECTED = re.compile(r"Selected (\d+) of 60")


@pytest.fixture
def served_demo(tmp_path):
    if not Path(CHROMIUM).exists() or shutil.which("chromium") is None:
        pytest.skip(f"Chromium is missing at {CHROMIUM} (apt-get install -y chromium)")
    pytest.importorskip("playwright.sync_api", reason="python playwright is not installed")
    port, rerun_port = free_port(), free_port()
    while rerun_port + 1 == port:
        rerun_port = free_port()
    env = {**os.environ, "CALIBRA_HOME": str(tmp_path / "home")}
    process = subprocess.Popen(
        [sys.executable, "-m", "calibra_engine.cli", "inspect", "--no-open",
         "--port", str(port), "--rerun-port", str(rerun_port)],
        stdout=subprocess.PIPE, stderr=subprocess.STDOUT, env=env, cwd=tmp_path,
    )  # fmt: skip
    try:
        assert wait_for_port("127.0.0.1", port, timeout_s=30), "panel did not start"
        yield port, rerun_port, process
    finally:
        if process.poll() is None:
            process.send_signal(signal.SIGINT)
            try:
                process.wait(timeout=15)
            except subprocess.TimeoutExpired:
                process.kill()
                process.wait()
        process.stdout.close()


def _shots() -> Path | None:
    target = os.environ.get("CALIBRA_SCREENSHOTS")
    if not target:
        return None
    path = Path(target)
    path.mkdir(parents=True, exist_ok=True)
    return path


def test_slider_changes_selection_and_viewer_renders(served_demo, tmp_path):
    from playwright.sync_api import sync_playwright

    port, rerun_port, process = served_demo
    shots = _shots() or tmp_path
    with sync_playwright() as pw:
        browser = pw.chromium.launch(executable_path=CHROMIUM, headless=True, args=CHROMIUM_ARGS)
        try:
            page = browser.new_page(viewport={"width": 1400, "height": 900})
            page.goto(f"http://127.0.0.1:{port}/", timeout=20_000)
            # the demo opens at 30 % retention: 0.3 × 60 = 18 episodes kept
            page.get_by_text(SELECTED).first.wait_for(timeout=20_000)
            before = page.get_by_text(SELECTED).first.inner_text()
            assert SELECTED.search(before).group(1) == "18"
            slider = page.get_by_role("slider").first
            slider.focus()
            for _ in range(20):  # +20 percentage points → 50 % of 60 = 30 requested
                slider.press("ArrowRight")
            page.wait_for_function(
                "() => !document.body.innerText.includes('Selected 18 of 60')", timeout=10_000
            )
            after = SELECTED.search(page.get_by_text(SELECTED).first.inner_text()).group(1)
            assert int(after) > 18
            page.screenshot(path=str(shots / "inspector_panel.png"))
            link = page.locator("#calibra-rerun-link").get_attribute("href")
            assert link.startswith(f"http://127.0.0.1:{rerun_port}/?url=rerun%2Bhttp")
            assert link.endswith("&renderer=webgl")
            viewer = browser.new_page(viewport={"width": 1600, "height": 1000})
            viewer.goto(link, timeout=20_000)
            viewer.locator("canvas").first.wait_for(timeout=20_000)
            viewer.wait_for_timeout(5_000)  # let the viewer fetch the recording and draw
            shot = shots / "inspector_rerun.png"
            viewer.screenshot(path=str(shot))
            assert shot.stat().st_size > 10_000
        finally:
            browser.close()
    assert process.poll() is None, "the inspector died while the browser used it"
