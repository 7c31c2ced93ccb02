"""Copy a run's figures into ``docs/figures/`` and screenshot its run page into ``docs/run_page.png``.

    mobitasc run --seed 0 --out /tmp/s0 --force && python tools/docs_figures.py /tmp/s0

The figures are stored with a 256-colour palette (a third of the size, the same to the eye); the
page is shot in a headless Chromium (Debian's ``chromium``), as the run page's test does.
"""

from __future__ import annotations

import pathlib
import shutil
import subprocess
import sys

from PIL import Image

from mobitasc.experiments.figures import FIGURES
from mobitasc.experiments.run_page import PAGE

DOCS = pathlib.Path(__file__).resolve().parents[1] / "docs"


def main(run: pathlib.Path) -> None:
    out = DOCS / "figures"
    out.mkdir(exist_ok=True)
    for name in FIGURES:
        with Image.open(run / name) as image:
            image.convert("RGB").quantize(256).save(out / name, optimize=True)
    browser = shutil.which("chromium") or shutil.which("chromium-browser")
    if browser is None:
        sys.exit("no chromium on PATH: apt-get install -y chromium")
    shot = DOCS / "run_page.png"
    subprocess.run(
        [browser, "--headless", "--no-sandbox", "--disable-gpu", "--hide-scrollbars", f"--screenshot={shot}"]
        + ["--window-size=1200,1500", (run / PAGE).resolve().as_uri()],
        check=True,
        capture_output=True,
    )
    with Image.open(shot) as image:
        image.convert("RGB").quantize(256).save(shot, optimize=True)


if __name__ == "__main__":
    main(pathlib.Path(sys.argv[1]))
