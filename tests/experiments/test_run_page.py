"""The run page, DIR/index.html: what it holds, its links, and how it shows in a real headless Chromium."""

import html.parser
import json

import numpy as np
import pytest

from mobitasc.experiments.episode import run_episode
from mobitasc.experiments.figures import FIGURES
from mobitasc.experiments.run_page import write_run_page
from mobitasc.experiments.scenario import load_scenario
from tests.experiments.headless_chromium import open_page, pixels_near

MAGENTA = "#ff00ff"  # no colour of the page itself: where the figure shows
METRICS = {
    "seed": 7,
    "outcome": "ok",
    "success": True,
    "cans_total": 2,
    "cans_placed": 2,
    "sim_time_s": 20.5,
    "cans": [
        {"can": 0, "placed": True, "placement_error_mm": 0.123, "failure": None},
        {"can": 1, "placed": False, "placement_error_mm": 4.567, "failure": "slid <off> & lost"},
    ],
    "transitions": [[0.0, "pick_approach"], [2.5, "pick_descend"]],
    "max_true_force_n": 7.5,
}


class Links(html.parser.HTMLParser):
    """Every src and href on a page, and the text of its table cells."""

    def __init__(self):
        super().__init__()
        self.links, self.cells, self._in_cell = [], [], False

    def handle_starttag(self, tag, attrs):
        self.links += [value for name, value in attrs if name in ("src", "href")]
        self._in_cell = tag == "td"

    def handle_data(self, data):
        if self._in_cell:
            self.cells.append(data)
            self._in_cell = False


def _run_dir(tmp_path, metrics=METRICS, video=False):
    from PIL import Image

    (tmp_path / "metrics.json").write_text(json.dumps(metrics))
    Image.new("RGB", (300, 200), MAGENTA).save(tmp_path / "forces.png")
    if video:
        (tmp_path / "video.mp4").write_bytes(b"\0")
    return write_run_page(tmp_path)


def test_the_page_links_only_the_runs_own_files_and_escapes_the_text(tmp_path):
    page = _run_dir(tmp_path)
    parser = Links()
    parser.feed(page.read_text())
    assert parser.links and all((tmp_path / link).exists() for link in parser.links)  # relative, and there
    assert "forces.png" in parser.links and "velocities.png" not in parser.links  # figures that exist only
    assert "video.mp4" not in parser.links
    assert "0.12" in parser.cells and "4.57" in parser.cells  # the per-can placement errors
    assert "slid <off> & lost" in parser.cells  # as text, not markup
    assert "slid &lt;off&gt; &amp; lost" in page.read_text()


def test_the_page_links_the_video_when_the_run_made_one(tmp_path):
    parser = Links()
    parser.feed(_run_dir(tmp_path, video=True).read_text())
    assert "video.mp4" in parser.links


def test_chromium_shows_the_verdict_and_the_figure_without_console_errors(tmp_path):
    pixels, console = open_page(_run_dir(tmp_path), tmp_path / "shot.png")
    assert console == []
    banner = pixels_near(pixels[:200], "#e2f0d9")  # the success verdict's background, at the top
    assert banner.sum() > 20_000
    # The figure at its own size: all its 300 x 200 pixels, and nowhere else.
    assert abs(int(pixels_near(pixels, MAGENTA).sum()) - 300 * 200) < 300 * 200 * 0.02


def test_a_failed_run_shows_its_verdict_in_red(tmp_path):
    failed = {**METRICS, "success": False, "cans_placed": 1, "outcome": "time limit"}
    pixels, _ = open_page(_run_dir(tmp_path, failed), tmp_path / "shot.png", size=(800, 400))
    assert pixels_near(pixels[:200], "#f4cccc").sum() > 10_000 and pixels_near(pixels, "#e2f0d9").sum() == 0


def test_the_console_check_sees_a_script_error(tmp_path):
    page = tmp_path / "broken.html"
    page.write_text('<html><body><script>throw new Error("on purpose")</script></body></html>')
    _, console = open_page(page, tmp_path / "shot.png", size=(400, 300))
    assert any("on purpose" in line for line in console)


@pytest.mark.episode
def test_a_runs_page_shows_its_figures_in_chromium(tmp_path):
    metrics = run_episode(load_scenario(overrides=["cans.count=1", "time_limit=40"]), tmp_path)
    assert {name for name in FIGURES} <= {p.name for p in tmp_path.iterdir()}
    pixels, console = open_page(tmp_path / "index.html", tmp_path / "shot.png", size=(1200, 3000))
    assert console == []
    assert pixels_near(pixels[:200], "#e2f0d9" if metrics["success"] else "#f4cccc").sum() > 20_000
    # The first figures (Fig. 7's z-force, red; x-force, blue): drawn, not a broken image.
    assert pixels_near(pixels, "#d62728", 20).sum() > 300 and pixels_near(pixels, "#1f77b4", 20).sum() > 300
    parser = Links()
    parser.feed((tmp_path / "index.html").read_text())
    assert all((tmp_path / link).exists() for link in parser.links)
    assert f"{metrics['cans'][0]['placement_error_mm']:.2f}" in parser.cells
    assert np.isfinite(metrics["cans"][0]["placement_error_mm"])
