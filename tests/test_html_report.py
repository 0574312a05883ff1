"""The HTML report is one self-contained file that renders offline in headless Chromium."""

from __future__ import annotations

import re
from pathlib import Path

import numpy as np
import pytest

from calibra_engine.cli import main
from calibra_engine.reports import DiagnosticReport, EpisodeResult, Flag
from calibra_engine.reports.html import histogram_svg, render_html
from tests.conftest import REPO_ROOT

CHROMIUM = Path("/usr/bin/chromium")
CHROMIUM_ARGS = [
    "--no-sandbox",
    "--disable-gpu",
    "--disable-background-networking",
    "--disable-component-update",
    "--disable-sync",
    "--no-first-run",
]
# anything that would make a browser fetch: URLs, src/href attributes, scripts, CSS imports
EXTERNAL = re.compile(
    r"https?://|//[a-z0-9.-]+\.[a-z]{2,}/|\bsrc=|\bhref=|<script|@import|url\(", re.I
)


@pytest.fixture(scope="module")
def demo_html(tmp_path_factory) -> Path:
    out = tmp_path_factory.mktemp("html") / "demo.html"
    home = out.parent / "home"
    mp = pytest.MonkeyPatch()
    mp.setenv("CALIBRA_HOME", str(home))
    try:
        assert main(["report", str(REPO_ROOT / "assets" / "demo"), "--html", str(out)]) == 0
    finally:
        mp.undo()
    return out


def test_report_is_self_contained(demo_html: Path):
    html = demo_html.read_text()
    assert EXTERNAL.search(html) is None
    for section in (
        "Summary",
        "Metrics",
        "Per-axis distributions",
        "Worst episodes",
        "Predicted training success per policy",
    ):
        assert f">{section}" in html
    for policy in ("act", "diffusion", "bc-mlp", "vla"):
        assert f"<td>{policy}</td>" in html
    assert html.count("<svg") >= 10


def test_text_is_escaped():
    report = DiagnosticReport(
        dataset={"path": "<script>alert(1)</script>"},
        metrics={},
        episodes=[
            EpisodeResult(
                0, 5, "WARN", (Flag("idle", 0, "WARN", 1.0, 0.5, "task.idle_rate", "a <b> & c"),)
            )
        ],
    )
    html = render_html(report)
    assert "<script>" not in html
    assert "&lt;script&gt;" in html
    assert "a &lt;b&gt; &amp; c" in html


def test_histogram_svg_bars():
    svg = histogram_svg(np.array([0.0, 0.0, 1.0, np.nan]), n_bins=2, height=90)
    # two bins: counts 2 and 1; the tallest bar is height - 16 = 74 px
    assert svg.count("<rect") == 3  # frame + 2 bars
    assert 'height="74.0"' in svg and 'height="37.0"' in svg
    assert histogram_svg(np.array([np.nan])).count("<rect") == 1


@pytest.mark.browser
def test_renders_offline_in_headless_chromium(demo_html: Path):
    if not CHROMIUM.exists():
        pytest.skip("Debian chromium not installed at /usr/bin/chromium (apt-get install chromium)")
    sync_api = pytest.importorskip("playwright.sync_api", reason="python playwright not installed")
    requests: list[str] = []
    with sync_api.sync_playwright() as playwright:
        browser = playwright.chromium.launch(
            executable_path=str(CHROMIUM), headless=True, args=CHROMIUM_ARGS
        )
        try:
            page = browser.new_page()
            page.on("request", lambda request: requests.append(request.url))
            page.goto(demo_html.as_uri(), wait_until="load")
            assert page.title().startswith("calibra report:")
            assert page.locator("svg").count() >= 10
            assert page.locator("h2", has_text="Worst episodes").count() == 1
            box = page.locator("svg").first.bounding_box()
            assert box is not None and box["width"] == 240
        finally:
            browser.close()
    assert requests == [demo_html.as_uri()]
