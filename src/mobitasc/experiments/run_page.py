"""The run page: ``DIR/index.html``, a run's metrics, its per-can table, figures and video for a
person to open in a browser. One file, its style inline and no script; the figures, the video and
the run's files are relative links, so the directory can be moved or copied whole."""

from __future__ import annotations

import html
import json
import pathlib

from mobitasc.estimation.rerun import SETTINGS_FILE
from mobitasc.experiments.figures import FIGURES
from mobitasc.experiments.video import VIDEO  # written by ``mobitasc run --video``; linked when present
from mobitasc.io.logs.output_dir import write_atomically

PAGE = "index.html"
RUN_FILES = ("metrics.json", "log.csv", "scenario.yaml", SETTINGS_FILE, "rosbag")

# The per-can table: (metrics key, heading, format).
CAN_COLUMNS = (
    ("can", "can", "{}"),
    ("placed", "placed", "{}"),
    ("placement_error_mm", "placement error [mm]", "{:.2f}"),
    ("tilt_deg", "tilt [deg]", "{:.2f}"),
    ("force_rms_error_n", "z force RMS error [N]", "{:.2f}"),
    ("peak_force_n", "peak force [N]", "{:.2f}"),
    ("duration_s", "duration [s]", "{:.1f}"),
    ("radius_m", "radius [mm]", "{:.1f}"),
    ("height_m", "height [mm]", "{:.1f}"),
    ("failure", "failure", "{}"),
)
SUMMARY = ("outcome", "cans_placed", "cans_total", "sim_time_s", "wall_s", "seed", "skill", "link", "estimator_method")
SHOWN_ELSEWHERE = {"cans", "transitions", *SUMMARY}

STYLE = """
body { font: 15px/1.45 system-ui, sans-serif; margin: 0 auto; max-width: 1100px; padding: 1em 1.5em;
       color: #222; background: #fff; }
h1 { font-size: 1.6em; margin: 0.2em 0; } h2 { font-size: 1.2em; margin-top: 1.6em; }
.verdict { font-size: 1.2em; font-weight: 600; padding: 0.5em 0.8em; border-radius: 4px; }
.ok { background: #e2f0d9; color: #1e5a12; } .failed { background: #f4cccc; color: #7a1010; }
table { border-collapse: collapse; margin: 0.5em 0; } td, th { border: 1px solid #ccc; padding: 3px 8px; }
th { background: #f2f2f2; text-align: left; } td.num { text-align: right; font-variant-numeric: tabular-nums; }
figure { margin: 1em 0; } figure img, video { max-width: 100%; border: 1px solid #ddd; }
figcaption { color: #555; font-size: 0.9em; } code { font-size: 0.92em; }
"""


def _cell(value, form: str = "{}") -> str:
    if value is None:
        return "–"
    if isinstance(value, float) and form != "{}":
        return html.escape(form.format(value))
    if isinstance(value, (dict, list)):
        return f"<code>{html.escape(json.dumps(value))}</code>"
    return html.escape(str(value))


def _can_value(can: dict, key: str):
    value = can.get(key)
    if key in ("radius_m", "height_m") and isinstance(value, float):
        return 1e3 * value  # shown in mm
    if key == "can" and isinstance(value, int):
        return value + 1  # the figures count the cans from 1
    return value


def can_table(cans: list[dict]) -> str:
    columns = [c for c in CAN_COLUMNS if any(c[0] in can for can in cans)]
    head = "".join(f"<th>{html.escape(title)}</th>" for _, title, _ in columns)
    rows = []
    for can in cans:
        cells = []
        for key, _, form in columns:
            value = _can_value(can, key)
            numeric = isinstance(value, (int, float)) and not isinstance(value, bool)
            cells.append(f'<td class="num">{_cell(value, form)}</td>' if numeric else f"<td>{_cell(value)}</td>")
        rows.append("<tr>" + "".join(cells) + "</tr>")
    return f'<table id="cans"><tr>{head}</tr>{"".join(rows)}</table>'


def key_value_table(items: dict, table_id: str) -> str:
    rows = "".join(f"<tr><th>{html.escape(str(k))}</th><td>{_cell(v, '{:.4g}')}</td></tr>" for k, v in items.items())
    return f'<table id="{table_id}">{rows}</table>'


def measured_items(measured: dict) -> dict:
    """The figures' measurements, flattened to one line each."""
    items = {}
    for name, value in measured.get("estimate_inside_3sigma", {}).items():
        items[f"estimate {name} inside ±3σ"] = f"{100 * value:.1f} % of the refreshes"
    for name, value in measured.get("joint_margin_deg", {}).items():
        items[f"{name}: least margin to a limit"] = f"{value:.1f}°"
    if "elbow_clearance_min_m" in measured:
        items["elbow: least height above the plate"] = f"{1e3 * measured['elbow_clearance_min_m']:.0f} mm"
    return items


def render_page(out: pathlib.Path, metrics: dict, measured: dict | None = None) -> str:
    """The page's HTML for the run in ``out`` (links only to the files there)."""
    success = bool(metrics.get("success"))
    verdict = (
        f"{'placed' if success else 'FAILED:'} {metrics.get('cans_placed')} of {metrics.get('cans_total')} cans; "
        f"outcome: {metrics.get('outcome')}"
    )
    parts = [
        "<!DOCTYPE html>",
        '<html lang="en"><head><meta charset="utf-8">',
        '<meta name="viewport" content="width=device-width, initial-scale=1">',
        f"<title>mobitasc run: seed {_cell(metrics.get('seed'))}, {html.escape(str(metrics.get('outcome')))}</title>",
        f"<style>{STYLE}</style></head><body>",
        f"<h1>mobitasc run, seed {_cell(metrics.get('seed'))}</h1>",
        f'<p id="verdict" class="verdict {"ok" if success else "failed"}">{html.escape(verdict)}</p>',
        key_value_table({k: metrics.get(k) for k in SUMMARY if k in metrics}, "summary"),
        "<h2>Cans</h2>",
        can_table(metrics.get("cans", [])),
    ]
    if measured:
        parts += ["<h2>Measured in the figures</h2>", key_value_table(measured_items(measured), "measured")]
    if (out / VIDEO).is_file():
        parts += ["<h2>Video</h2>", f'<video id="video" src="{VIDEO}" controls preload="metadata"></video>']
    parts.append("<h2>Figures</h2>")
    for name, caption in FIGURES.items():
        if (out / name).is_file():
            parts.append(
                f'<figure><a href="{name}"><img src="{name}" alt="{html.escape(caption)}"></a>'
                f"<figcaption>{html.escape(caption)}</figcaption></figure>"
            )
    transitions = metrics.get("transitions") or []
    rows = "".join(f"<tr><td class='num'>{t:.3f}</td><td>{html.escape(str(s))}</td></tr>" for t, s in transitions)
    parts += [
        f"<h2>Transitions</h2><details><summary>{len(transitions)} state changes</summary>",
        f'<table id="transitions"><tr><th>time [s]</th><th>state</th></tr>{rows}</table></details>',
        "<h2>All metrics</h2>",
        key_value_table({k: v for k, v in metrics.items() if k not in SHOWN_ELSEWHERE}, "metrics"),
        "<h2>Files</h2><ul>",
        *(f'<li><a href="{name}">{name}</a></li>' for name in RUN_FILES if (out / name).exists()),
        "</ul></body></html>",
    ]
    return "\n".join(parts) + "\n"


def write_run_page(out: pathlib.Path, measured: dict | None = None) -> pathlib.Path:
    """Write ``out/index.html`` from ``out/metrics.json`` and the figures there; returns its path."""
    metrics = json.loads((out / "metrics.json").read_text())
    page = out / PAGE
    write_atomically(page, render_page(out, metrics, measured))
    return page
