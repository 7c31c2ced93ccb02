"""An episode's per-can metrics, judged on the simulator's truth: placed or not, the placement error, the forces."""

from __future__ import annotations

import math

import numpy as np

TOUCH_TOLERANCE = 0.002  # m: a can touches a wall or its neighbour within this gap
UPRIGHT_TOLERANCE = math.radians(5.0)


def _in_frame(pose: np.ndarray, point: np.ndarray) -> np.ndarray:
    return pose[:3, :3].T @ (point - pose[:3, 3])


def judge_cans(truth, records: list, plate_inner: float, expect: dict) -> list[dict]:
    """Per can: placed (released, upright, on the plate, inside, where ``expect`` says) and its error to the
    ideal place. ``expect`` gives x and y: ``wall`` (touching the wall at 0), ``neighbour`` (touching the
    previous can; the first touches the wall) or a coordinate in f1 (within ``tolerance``)."""
    corner = truth.plate_corner
    results, ideal = [], {"x": 0.0, "y": 0.0}
    for order, record in enumerate(records):
        k = record.index
        radius, height = truth.can_radii[k], truth.can_heights[k]
        centre = _in_frame(corner, truth.can_positions[k])
        w, x, y, z = truth.can_quaternions[k]
        axis_z = np.array([2 * (x * z + w * y), 2 * (y * z - w * x), 1 - 2 * (x * x + y * y)])
        tilt = math.acos(min(1.0, max(-1.0, float(corner[:3, 2] @ axis_z))))
        on_plate = abs(centre[2] - height / 2) < 0.005
        inside = (
            radius - TOUCH_TOLERANCE <= centre[0] <= plate_inner - radius + TOUCH_TOLERANCE
            and radius - TOUCH_TOLERANCE <= centre[1] <= plate_inner - radius + TOUCH_TOLERANCE
        )
        where = {}
        for i, name in enumerate(("x", "y")):
            target = expect[name]
            if target == "wall" or (target == "neighbour" and order == 0):
                where[name] = centre[i] - radius < TOUCH_TOLERANCE
                ideal[name] = radius
            elif target == "neighbour":
                previous = records[order - 1].index
                gap = (
                    np.linalg.norm(centre[:2] - _in_frame(corner, truth.can_positions[previous])[:2])
                    - radius
                    - truth.can_radii[previous]
                )
                where[name] = gap < TOUCH_TOLERANCE
                ideal[name] += truth.can_radii[previous] + radius
            else:
                where[name] = abs(centre[i] - target) <= expect["tolerance"]
                ideal[name] = target
        released = record.release_time is not None and truth.held_can != k
        placed = bool(released and on_plate and inside and tilt < UPRIGHT_TOLERANCE and where["x"] and where["y"])
        results.append(
            {
                "can": k,
                "placed": placed,
                "radius_m": float(radius),
                "height_m": float(height),
                "placement_error_mm": float(1000 * np.linalg.norm(centre[:2] - [ideal["x"], ideal["y"]])),
                "centre_mm": [float(1000 * centre[0]), float(1000 * centre[1])],  # where it stands in f1
                "tilt_deg": math.degrees(tilt),
                "failure": record.failure,
            }
        )
    return results


def force_metrics(rows: np.ndarray, columns: tuple[str, ...], can: int, expect: dict | None) -> dict:
    """The force RMS error on ``expect``'s axis in its force-controlled states and the peak contact
    force in its contact states (truth, tared where contact starts), from log rows with the named
    ``columns`` (can, phase, true_fx, true_fy, true_fz). ``expect``: axis, reference (N), the phase
    numbers of the controlled and the contact states; None: no force metrics."""
    if expect is None:
        return {"force_rms_error_n": None, "peak_force_n": None}
    can_at, phase_at = columns.index("can"), columns.index("phase")
    true_force = [columns.index(name) for name in ("true_fx", "true_fy", "true_fz")]
    mine = rows[rows[:, can_at] == can]
    contact = mine[np.isin(mine[:, phase_at], expect["contact"])]
    if not len(contact):
        return {"force_rms_error_n": None, "peak_force_n": None}
    forces = contact[:, true_force] - contact[0, true_force]
    controlled = forces[np.isin(contact[:, phase_at], expect["controlled"])]
    axis = "xyz".index(expect["axis"])
    reference = expect["reference"]
    rms = float(np.sqrt(np.mean((controlled[:, axis] - reference) ** 2))) if len(controlled) else None
    return {"force_rms_error_n": rms, "peak_force_n": float(np.linalg.norm(forces, axis=1).max())}
