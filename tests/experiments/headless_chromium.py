"""A page opened in a real headless Chromium (Debian's ``chromium``): its screenshot as pixels, and
the console messages it logged (the run page has no script: any message is an error)."""

from __future__ import annotations

import pathlib
import shutil
import subprocess

import numpy as np
import pytest


def chromium() -> str:
    """The browser's path; the test is skipped, saying so, where none is installed."""
    for name in ("chromium", "chromium-browser"):
        path = shutil.which(name)
        if path:
            return path
    pytest.skip("no chromium on PATH: `apt-get install -y chromium` (.ci/run installs it)")


def open_page(page: pathlib.Path, screenshot: pathlib.Path, size=(1200, 1800)) -> tuple[np.ndarray, list[str]]:
    """Load ``page``; returns the screenshot (rows, columns, RGB 0-255) and the console's lines."""
    from PIL import Image

    result = subprocess.run(
        [
            chromium(),
            "--headless",
            "--no-sandbox",
            "--disable-gpu",
            "--hide-scrollbars",
            "--enable-logging=stderr",
            "--v=0",
            f"--screenshot={screenshot}",
            f"--window-size={size[0]},{size[1]}",
            page.resolve().as_uri(),
        ],
        capture_output=True,
        text=True,
        timeout=120,
    )
    assert result.returncode == 0, result.stderr[-2000:]
    console = [line for line in result.stderr.splitlines() if "CONSOLE" in line or "Uncaught" in line]
    with Image.open(screenshot) as image:
        pixels = np.asarray(image.convert("RGB"), dtype=int)
    return pixels, console


def pixels_near(pixels: np.ndarray, colour: str, tolerance: int = 6) -> np.ndarray:
    """Per pixel: whether it is within ``tolerance`` of ``colour`` (#rrggbb) in every channel."""
    rgb = np.array([int(colour[k : k + 2], 16) for k in (1, 3, 5)])
    return np.all(np.abs(pixels - rgb) <= tolerance, axis=-1)
