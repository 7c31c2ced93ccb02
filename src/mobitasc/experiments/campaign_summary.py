"""A campaign's statistics: success rates with their Wilson intervals, distributions, failure
kinds and safety counts, the summary's figure and its printed form."""

from __future__ import annotations

import collections
import math
import pathlib
import typing

import numpy as np

from mobitasc.sim.faults import FAULT_KINDS

Z95 = 1.959963984540054  # two-sided 95 % quantile of the standard normal
PERCENTILES = (5, 25, 50, 75, 95, 99)


# ----------------------------------------------------------------------------- statistics
def wilson_interval(successes: int, n: int, z: float = Z95) -> tuple[float, float] | None:
    """Wilson score interval for a binomial proportion: the p with |successes/n - p| <= z sqrt(p(1-p)/n).
    Unlike the normal approximation it stays inside [0, 1] and is not empty at 0 or n successes."""
    if n == 0:
        return None
    p = successes / n
    denominator = 1 + z * z / n
    centre = (p + z * z / (2 * n)) / denominator
    half = z / denominator * math.sqrt(p * (1 - p) / n + z * z / (4 * n * n))
    return max(0.0, centre - half), min(1.0, centre + half)


def distribution(values: typing.Iterable) -> dict:
    """count, mean, sample std, min, percentiles (linear interpolation) and max of the finite values."""
    data = np.array([v for v in values if v is not None and math.isfinite(v)], float)
    if data.size == 0:
        return {"count": 0}
    out = {
        "count": int(data.size),
        "mean": float(data.mean()),
        "std": float(data.std(ddof=1)) if data.size > 1 else 0.0,
        "min": float(data.min()),
    }
    out.update({f"p{q}": float(v) for q, v in zip(PERCENTILES, np.percentile(data, PERCENTILES))})
    out["max"] = float(data.max())
    return out


def _cans(record: dict) -> list[dict]:
    return record.get("cans") or []


def _placement_errors(record: dict) -> list[float]:
    return [c.get("placement_error_mm") for c in _cans(record) if c.get("placed")]


def _kind(record: dict) -> str:
    return str(record.get("outcome", "unknown")).split(":")[0].strip()


def safety_counts(records: list[dict]) -> dict:
    """Episodes, crashes (outcome "crash..."), errors, unsafe episodes (true contact force above the
    safety limit or a joint limit hit), cans lost and successes among ``records``; where episodes
    wrote their output folders (a campaign's ``--logs``), ``bags``: those that hold a bag."""
    outcomes = [str(r.get("outcome", "")) for r in records]
    bags = {"bags": sum(bool(r.get("bag")) for r in records)} if any("logs" in r for r in records) else {}
    return {
        **bags,
        "episodes": len(records),
        "crashes": sum(o.startswith("crash") for o in outcomes),
        "errors": sum(o.startswith("error") for o in outcomes),
        "unsafe": sum(bool(r.get("unsafe")) for r in records),
        "cans_lost": sum(r.get("cans_lost") or 0 for r in records),
        "successes": sum(bool(r.get("success")) for r in records),
        "outcomes": dict(collections.Counter(_kind(r) for r in records).most_common()),
    }


def _worst_key(record: dict):
    # Failures first, fewest cans placed first, then the largest placement error.
    total = record.get("cans_total") or 0
    fraction = (record.get("cans_placed") or 0) / total if total else 0.0
    errors = [e for e in _placement_errors(record) if e is not None]
    return (bool(record.get("success")), fraction, -max(errors, default=0.0), record["index"])


def summarize(records: list[dict], worst: int = 10) -> dict:
    """The campaign's statistics.

    ``success_rate`` (every can placed) with its Wilson 95 % interval ``success_rate_ci95``;
    ``outcomes``: episodes by the outcome's kind (the text before any ':'); ``can_failures``: the
    cans not placed by their ``failure`` text ("unreported" where the episode gave none); distributions
    (:func:`distribution`) of ``placement_error_mm`` and ``time_per_can_s`` over placed cans, of
    ``force_rms_error_n`` and ``peak_force_n`` over the cans that report one, and of the episodes'
    ``episode_wall_s``; ``worst_episodes``: failures first (fewest cans placed), then the largest
    placement error, each with its seed. ``crashes``, ``unsafe``, ``cans_lost`` (and ``bags``) over
    all episodes (:func:`safety_counts`), and where episodes had injected faults, ``by_fault``: those counts per
    fault kind and in ``total``.
    """
    n = len(records)
    successes = sum(bool(r.get("success")) for r in records)
    interval = wilson_interval(successes, n)
    cans = [c for r in records for c in _cans(r)]
    placed = [c for c in cans if c.get("placed")]
    outcomes = collections.Counter(_kind(r) for r in records)
    why = collections.Counter(str(c.get("failure") or "unreported") for c in cans if not c.get("placed"))
    ranked = sorted(records, key=_worst_key)[:worst]
    counts = safety_counts(records)
    present = {r["fault"] for r in records if r.get("fault")}
    kinds = [k for k in FAULT_KINDS if k in present] + sorted(present - set(FAULT_KINDS))
    by_fault = {kind: safety_counts([r for r in records if r.get("fault") == kind]) for kind in kinds}
    if by_fault:
        by_fault["total"] = counts
    return {
        "episodes": n,
        "successes": successes,
        "success_rate": successes / n if n else None,
        "success_rate_ci95": list(interval) if interval else None,
        "outcomes": dict(sorted(outcomes.items(), key=lambda item: -item[1])),
        "can_failures": dict(sorted(why.items(), key=lambda item: -item[1])),
        "crashes": counts["crashes"],
        "unsafe": counts["unsafe"],
        "cans_lost": counts["cans_lost"],
        **({"bags": counts["bags"]} if "bags" in counts else {}),
        "by_fault": by_fault,
        "cans_total": sum(r.get("cans_total") or 0 for r in records),
        "cans_placed": sum(r.get("cans_placed") or 0 for r in records),
        "placement_error_mm": distribution(c.get("placement_error_mm") for c in placed),
        "force_rms_error_n": distribution(c.get("force_rms_error_n") for c in cans),
        "peak_force_n": distribution(c.get("peak_force_n") for c in cans),
        "time_per_can_s": distribution(c.get("duration_s") for c in placed),
        "episode_wall_s": distribution(r.get("wall_s") for r in records),
        "worst_episodes": [
            {
                "index": r["index"],
                "seed": r["seed"],
                "outcome": r.get("outcome"),
                "success": bool(r.get("success")),
                "cans_placed": r.get("cans_placed"),
                "cans_total": r.get("cans_total"),
                "max_placement_error_mm": max((e for e in _placement_errors(r) if e is not None), default=None),
            }
            for r in ranked
        ],
    }


def plot_summary(records: list[dict], summary: dict, path: pathlib.Path) -> None:
    """Histograms of placement error, force RMS error and time per can, and the outcomes."""
    # The object API with the Agg canvas: no pyplot state and no change to the caller's backend.
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.figure import Figure

    cans = [c for r in records for c in _cans(r)]
    placed = [c for c in cans if c.get("placed")]
    panels = (
        ("placement error [mm]", [c.get("placement_error_mm") for c in placed]),
        ("force RMS error [N]", [c.get("force_rms_error_n") for c in cans]),
        ("time per placed can [s]", [c.get("duration_s") for c in placed]),
    )
    figure = Figure(figsize=(11, 7.5))
    FigureCanvasAgg(figure)
    axes = figure.subplots(2, 2).ravel()
    for ax, (label, values) in zip(axes, panels):
        values = [v for v in values if v is not None]
        if values:
            ax.hist(values, bins=min(40, max(5, len(values) // 5)), color="tab:blue", alpha=0.8)
            ax.axvline(float(np.median(values)), color="k", linestyle="--", label=f"median {np.median(values):.3g}")
            ax.legend(loc="upper right")
        else:
            ax.text(0.5, 0.5, "no data", ha="center", va="center", transform=ax.transAxes)
        ax.set_xlabel(label)
        ax.set_ylabel("cans")
    # Successes apart from the failures by outcome: an episode may end "ok" with a can not placed.
    bars = collections.Counter("all placed" if r.get("success") else _kind(r) for r in records)
    names = sorted(bars, key=lambda name: (name != "all placed", -bars[name]))
    axes[3].bar(
        names,
        [bars[name] for name in names],
        color=["tab:green" if name == "all placed" else "tab:red" for name in names],
    )
    axes[3].set_ylabel("episodes")
    axes[3].set_xlabel("every can placed (green); the others by outcome (red)")
    rate, interval = summary["success_rate"], summary["success_rate_ci95"]
    title = f"{summary['episodes']} episodes"
    if rate is not None:
        title += f": success {100 * rate:.1f} % (95 % CI {100 * interval[0]:.1f}-{100 * interval[1]:.1f} %)"
    figure.suptitle(title)
    figure.tight_layout()
    figure.savefig(path, dpi=100)


def format_summary(summary: dict, out: pathlib.Path) -> str:
    speed = summary["episodes_per_minute"] or 0.0
    head = f"episodes            {summary['episodes']} ({summary['episodes_run']} run now, {summary['wall_s']:.1f} s"
    lines = [f"{head}, {speed:.1f} per minute)"]
    if summary["success_rate"] is not None:
        low, high = summary["success_rate_ci95"]
        rate = 100 * summary["success_rate"]
        lines.append(f"success rate        {rate:.1f} % (95 % CI {100 * low:.1f} - {100 * high:.1f} %)")
    lines.append(f"outcomes            {', '.join(f'{k} {v}' for k, v in summary['outcomes'].items())}")
    if summary["can_failures"]:
        lines.append(f"cans not placed     {', '.join(f'{k} {v}' for k, v in summary['can_failures'].items())}")
    for key, unit in (("placement_error_mm", "mm"), ("force_rms_error_n", "N"), ("time_per_can_s", "s")):
        d = summary[key]
        if d["count"]:
            lines.append(
                f"{key:<20}median {d['p50']:.3g} {unit}, p95 {d['p95']:.3g} {unit}, max {d['max']:.3g} {unit}"
                f" ({d['count']} cans)"
            )
    lines.append(
        f"crashes, unsafe      {summary['crashes']}, {summary['unsafe']} episodes; cans lost {summary['cans_lost']}"
    )
    if "bags" in summary:
        lines.append(f"bags                {summary['bags']} of {summary['episodes']} episodes")
    for kind, counts in summary["by_fault"].items():
        lines.append(
            f"  {kind:<18}{counts['episodes']} episodes: crashes {counts['crashes']}, unsafe {counts['unsafe']}, "
            f"cans lost {counts['cans_lost']}, every can placed {counts['successes']}"
        )
    failed = [w for w in summary["worst_episodes"] if not w["success"]]
    if failed:
        lines.append("failed (seed)       " + ", ".join(f"{w['seed']} ({w['outcome']})" for w in failed[:5]))
    lines.append(f"results in {out}")
    return "\n".join(lines)
