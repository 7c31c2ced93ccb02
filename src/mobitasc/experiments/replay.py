"""A run's 3D replay as a Rerun recording (``.rrd``), from its folder (:mod:`.replay_run`).

The entity tree is the TF tree: each frame is an entity under its parent (``world/odom/base_x_link/
.../plate``), its edge a ``Transform3D`` on the ``time`` timeline (s on the run's clock), so the
viewer composes the poses as a TF consumer does. Each URDF link draws its visuals (boxes,
cylinders, spheres) in its own entity: the base at the estimated pose (the controller's /tf), and
beside it the true base as a red wireframe box, with both paths on the floor. The cans are the
truth's cylinders, the F/T reading an arrow at the plate and, with the truth, time series; the
state changes are a text log, metrics.json a text panel. Rerun (the ``replay`` extra) is
imported here only.
"""

from __future__ import annotations

import math
import pathlib
import xml.etree.ElementTree as ET

import numpy as np
import rerun as rr
import rerun.blueprint as rrb

from mobitasc.experiments.replay_run import RunReplay
from mobitasc.io.logs.tf_tree import rpy_quaternion

__all__ = ["CAN", "PLATE", "TIMELINE", "blueprint", "link_color", "write_recording"]

TIMELINE = "time"
# Saturated, far-apart colours: a screenshot's pixels tell the parts apart
ARM, BASE, PLATE, CAN, TRUTH = (40, 90, 230), (140, 140, 140), (30, 200, 60), (250, 150, 0), (230, 30, 30)
LINK_COLORS = {"base_link": BASE, "plate": PLATE, "ft_body": (60, 60, 60)}
FT_COLORS = ((220, 50, 50), (40, 160, 40), (40, 80, 220))  # fx, fy, fz: the reading; the truth paler
TRUTH_COLORS = ((240, 160, 160), (150, 210, 150), (150, 170, 240))
FORCE_SCALE = 0.02  # m of arrow per N: a placement's 10 N as 0.2 m
FLOOR_Z = 0.002  # m: the paths just above the ground grid
SHAPES = {"box": ("size",), "cylinder": ("radius", "length"), "sphere": ("radius",)}


def link_color(link: str) -> tuple[int, int, int]:
    """A link's colour: the arm's links share one, the base and the plate have their own."""
    return LINK_COLORS.get(link, ARM)


def _floats(element, attribute: str) -> tuple[float, ...]:
    return tuple(float(v) for v in (element.get(attribute, "0 0 0") if element is not None else "0 0 0").split())


def visuals(urdf: str) -> dict[str, list[tuple]]:
    """Each link's visuals as (shape, origin xyz, origin quaternion xyzw, sizes): box (x, y, z), cylinder
    (radius, length), sphere (radius,). A mesh has nothing here to draw from: the shipped URDFs have none."""
    by_link: dict[str, list[tuple]] = {}
    for link in ET.fromstring(urdf).iter("link"):
        for visual in link.findall("visual"):
            origin = visual.find("origin")
            for shape, attributes in SHAPES.items():
                element = visual.find(f"geometry/{shape}")
                if element is not None:
                    sizes = tuple(float(v) for a in attributes for v in element.get(a).split())
                    pose = (_floats(origin, "xyz"), rpy_quaternion(*_floats(origin, "rpy")))
                    by_link.setdefault(link.get("name"), []).append((shape, *pose, sizes))
    return by_link


def _shapes(shape: str, items: list[tuple], color, **style):
    centers, quaternions = [i[1] for i in items], [i[2] for i in items]
    colors = [color] * len(items)
    if shape == "box":
        return rr.Boxes3D(sizes=[i[3] for i in items], centers=centers, quaternions=quaternions, colors=colors, **style)
    if shape == "cylinder":
        radii, lengths = [i[3][0] for i in items], [i[3][1] for i in items]
        return rr.Cylinders3D(
            radii=radii, lengths=lengths, centers=centers, quaternions=quaternions, colors=colors, **style
        )
    half_sizes = [[i[3][0]] * 3 for i in items]
    return rr.Ellipsoids3D(half_sizes=half_sizes, centers=centers, quaternions=quaternions, colors=colors, **style)


def _yaw_quaternions(yaw: np.ndarray) -> np.ndarray:
    zeros = np.zeros_like(yaw)
    return np.column_stack((zeros, zeros, np.sin(yaw / 2), np.cos(yaw / 2)))


def _log_robot(rec: rr.RecordingStream, run: RunReplay, by_link: dict[str, list[tuple]]) -> None:
    for child, edge in run.edges.items():
        path = run.path(child)
        if edge.static:
            rec.log(path, rr.Transform3D(translation=edge.translations[0], quaternion=edge.rotations[0]), static=True)
        else:
            rec.send_columns(
                path,
                indexes=[rr.TimeColumn(TIMELINE, duration=edge.times)],
                columns=rr.Transform3D.columns(translation=edge.translations, quaternion=edge.rotations),
            )
    for link, items in by_link.items():
        for shape in SHAPES:
            mine = [i for i in items if i[0] == shape]
            if mine:
                visual = _shapes(shape, mine, link_color(link), fill_mode="solid")
                rec.log(f"{run.path(link)}/visual_{shape}", visual, static=True)


def _log_base_truth(rec: rr.RecordingStream, run: RunReplay, by_link: dict[str, list[tuple]]) -> None:
    odom = run.path("odom")
    for name, (times, poses), color in (("estimated", run.base, ARM), ("true", run.true_base, TRUTH)):
        if len(times):
            strip = np.column_stack((poses[:, :2], np.full(len(poses), FLOOR_Z)))
            rec.log(f"{odom}/paths/{name}", rr.LineStrips3D([strip], colors=[color], radii=0.004), static=True)
    times, poses = run.true_base
    if not len(times):
        return
    translations = np.column_stack((poses[:, :2], np.zeros(len(poses))))
    rec.send_columns(
        f"{odom}/true_base",
        indexes=[rr.TimeColumn(TIMELINE, duration=times)],
        columns=rr.Transform3D.columns(translation=translations, quaternion=_yaw_quaternions(poses[:, 2])),
    )
    boxes = [i for i in by_link.get("base_link", []) if i[0] == "box"]
    if boxes:
        wireframe = _shapes("box", boxes, TRUTH, fill_mode="majorwireframe", radii=0.004)
        rec.log(f"{odom}/true_base/outline", wireframe, static=True)


def _log_forces(rec: rr.RecordingStream, run: RunReplay) -> None:
    times, wrenches = run.ft
    if len(times):
        rec.log(f"{run.path('plate')}/ft", rr.Arrows3D.from_fields(origins=[[0.0, 0.0, 0.0]]), static=True)
        rec.send_columns(
            f"{run.path('plate')}/ft",
            indexes=[rr.TimeColumn(TIMELINE, duration=times)],
            columns=rr.Arrows3D.columns(vectors=wrenches[:, :3] * FORCE_SCALE, colors=[TRUTH] * len(times)),
        )
    for source, (times, wrenches), colors in (("ft", run.ft, FT_COLORS), ("truth", run.true_wrench, TRUTH_COLORS)):
        for axis, name in enumerate(("fx", "fy", "fz")):
            if len(times):
                path = f"forces/{source}/{name}"
                rec.log(path, rr.SeriesLines(names=f"{source} {name} N", colors=colors[axis], widths=1.5), static=True)
                indexes = [rr.TimeColumn(TIMELINE, duration=times)]
                rec.send_columns(path, indexes=indexes, columns=rr.Scalars.columns(scalars=wrenches[:, axis]))


def _log_cans_and_state(rec: rr.RecordingStream, run: RunReplay) -> None:
    for t, rows in run.cans:
        rec.set_time(TIMELINE, duration=t)
        rec.log(
            "world/cans",
            rr.Cylinders3D(
                centers=rows[:, :3],
                quaternions=rows[:, 3:7],
                radii=rows[:, 7],
                lengths=rows[:, 8],
                colors=[CAN],
                fill_mode="solid",
            ),
        )
    for t, name in run.states:
        rec.set_time(TIMELINE, duration=t)
        rec.log("state", rr.TextLog(name, level="INFO"))
    if run.metrics is not None:
        rec.log("metrics", rr.TextDocument(_metrics_text(run.metrics), media_type="text/markdown"), static=True)


def _metrics_text(metrics: dict) -> str:
    lines = [
        f"**outcome** {metrics.get('outcome')}, {metrics.get('cans_placed')} of {metrics.get('cans_total')} placed",
        "",
    ]
    lines += ["| can | placed | error mm | peak N |", "|---|---|---|---|"]
    for can in metrics.get("cans", []):
        error = can.get("placement_error_mm")
        error = "-" if error is None or not math.isfinite(error) else f"{error:.2f}"
        lines.append(f"| {can.get('can')} | {can.get('placed')} | {error} | {can.get('peak_force_n', 0):.1f} |")
    return "\n".join(lines)


def blueprint(run: RunReplay) -> rrb.Blueprint:
    """One view: the 3D scene (looking at the arm and the base's path) beside the forces, state and metrics."""
    points = [run.edges[f].translations[0] for f in ("yumi_body",) if f in run.edges]
    if len(run.base[0]):
        points.append(np.append(run.base[1][:, :2].mean(axis=0), 0.0))
    target = np.mean(points, axis=0) + (0.0, 0.0, 0.4) if points else np.array((0.0, 0.0, 0.4))
    eye = rrb.EyeControls3D(position=target + (1.1, -0.9, 0.8), look_target=target, eye_up=(0.0, 0.0, 1.0))
    return rrb.Blueprint(
        rrb.Horizontal(
            rrb.Spatial3DView(origin="/world", name="robot", eye_controls=eye),
            rrb.Vertical(
                rrb.TimeSeriesView(origin="/forces", name="forces N"),
                rrb.TextLogView(origin="/state", name="state"),
                rrb.TextDocumentView(origin="/metrics", name="metrics"),
                row_shares=[2, 1, 1],
            ),
            column_shares=[3, 1],
        ),
        rrb.BlueprintPanel(state="collapsed"),
        rrb.SelectionPanel(state="collapsed"),
        rrb.TimePanel(state="expanded"),
    )


def write_recording(run: RunReplay, path) -> pathlib.Path:
    """Write the replay of ``run`` to the ``.rrd`` file ``path`` (its blueprint included)."""
    path = pathlib.Path(path)
    rec = rr.RecordingStream("mobitasc_replay")
    rec.save(path, default_blueprint=blueprint(run))
    by_link = visuals(run.urdf)
    rec.log("world", rr.ViewCoordinates.RIGHT_HAND_Z_UP, static=True)
    _log_robot(rec, run, by_link)
    _log_base_truth(rec, run, by_link)
    _log_forces(rec, run)
    _log_cans_and_state(rec, run)
    rec.flush()
    rec.disconnect()
    return path
