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
WAIT_MS = 90_000  # generous: the machine may be shared; every wait is on a condition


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
        assert wait_for_port("127.0.0.1", port, timeout_s=90), "panel did not start"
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


def _open_panel(browser, port: int):
    page = browser.new_page(viewport={"width": 1600, "height": 1000})
    page.goto(f"http://127.0.0.1:{port}/", timeout=60_000)
    # the demo opens at 30 % retention: 0.3 × 60 = 18 episodes kept
    page.get_by_text(SELECTED).first.wait_for(timeout=WAIT_MS)
    return page


def test_slider_changes_selection_and_viewer_renders(served_demo, tmp_path):
    from playwright.sync_api import sync_playwright

    port, rerun_port, process = served_demo
    shots = _shots() or tmp_path
    with sync_playwright() as pw:
        browser = pw.chromium.launch(executable_path=CHROMIUM, headless=True, args=CHROMIUM_ARGS)
        try:
            page = _open_panel(browser, port)
            before = page.get_by_text(SELECTED).first.inner_text()
            assert SELECTED.search(before).group(1) == "18"
            slider = page.get_by_role("slider").first
            slider.focus()
            page.keyboard.press("End")  # one key: 100 % → every eligible episode selected
            page.wait_for_function(
                "() => document.body.innerText.includes('not selected 0')", timeout=WAIT_MS
            )
            after = SELECTED.search(page.get_by_text(SELECTED).first.inner_text()).group(1)
            assert int(after) > 18
            # one window: the Rerun viewer is docked in the panel's page
            frame = page.locator("#calibra-rerun-frame")
            src = frame.get_attribute("src")
            assert src.startswith(f"http://127.0.0.1:{rerun_port}/?url=rerun%2Bhttp")
            assert src.endswith("&renderer=webgl")
            page.frame_locator("#calibra-rerun-frame").locator("canvas").first.wait_for(
                timeout=WAIT_MS
            )
            page.wait_for_timeout(3_000)  # let the viewer fetch the recording and draw
            shot = shots / "inspector_page.png"
            page.screenshot(path=str(shot))
            assert shot.stat().st_size > 10_000
        finally:
            browser.close()
    assert process.poll() is None, "the inspector died while the browser used it"


def test_episode_table_choice_changes_the_shown_episode(served_demo, tmp_path):
    from playwright.sync_api import sync_playwright

    port, _, process = served_demo
    shots = _shots() or tmp_path
    with sync_playwright() as pw:
        browser = pw.chromium.launch(executable_path=CHROMIUM, headless=True, args=CHROMIUM_ARGS)
        try:
            page = _open_panel(browser, port)
            table = page.locator("#calibra-episode-table")
            table.wait_for(timeout=WAIT_MS)
            assert "60 of 60 episodes · page 1 of 4" in table.inner_text()
            assert table.locator("tr[data-episode]").count() == 15
            # the demo opens on its first flagged episode; choose another one in the table
            opened = page.get_by_text(re.compile(r"Episode \d+: (FAIL|WARN)")).first
            opened.wait_for(timeout=WAIT_MS)
            first = int(re.search(r"Episode (\d+)", opened.inner_text()).group(1))
            choice = 13 if first != 13 else 12
            # the Rerun viewer takes the focus once when it loads (closing an open list)
            frame_canvas = page.frame_locator("#calibra-rerun-frame").locator("canvas").first
            frame_canvas.wait_for(timeout=WAIT_MS)
            page.get_by_role("combobox", name="Show row").click(timeout=WAIT_MS)
            page.get_by_role("option", name=re.compile(f"^{choice} · ")).click(timeout=WAIT_MS)
            page.get_by_text(re.compile(f"Episode {choice}: (PASS|WARN|FAIL)")).first.wait_for(
                timeout=WAIT_MS
            )
            page.wait_for_function(
                "(e) => document.querySelector(`#calibra-episode-table tr[data-episode='${e}']`)"
                ".getAttribute('style')?.includes('outline')",
                arg=choice,
                timeout=WAIT_MS,
            )
            table.screenshot(path=str(shots / "inspector_table.png"))
        finally:
            browser.close()
    assert process.poll() is None, "the inspector died while the browser used it"
