"""An episode's per-can metrics, judged on the simulator's truth: placed or not, the placement error, the forces."""

from __future__ import annotations

import math

import numpy as np

from mobitasc.strategy.pick_place import CanRecord

TOUCH_TOLERANCE = 0.002  # m: a can touches a wall or its neighbour within this gap
UPRIGHT_TOLERANCE = math.radians(5.0)


def _in_frame(pose: np.ndarray, point: np.ndarray) -> np.ndarray:
    return pose[:3, :3].T @ (point - pose[:3, 3])


def judge_cans(truth, records: list[CanRecord], plate_inner: float) -> list[dict]:
    """Per can: placed (upright, inside, touching the wall or the previous can), error to the ideal place."""
    corner = truth.plate_corner
    results, ideal_y = [], 0.0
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
        touches_x_wall = centre[0] - radius < TOUCH_TOLERANCE
        if order == 0:
            touches_y = centre[1] - radius < TOUCH_TOLERANCE
            ideal_y = radius
        else:
            previous = records[order - 1].index
            gap = (
                np.linalg.norm(centre[:2] - _in_frame(corner, truth.can_positions[previous])[:2])
                - radius
                - truth.can_radii[previous]
            )
            touches_y = gap < TOUCH_TOLERANCE
            ideal_y += truth.can_radii[previous] + radius
        released = record.release_time is not None and truth.held_can != k
        placed = bool(released and on_plate and inside and tilt < UPRIGHT_TOLERANCE and touches_x_wall and touches_y)
        results.append(
            {
                "can": k,
                "placed": placed,
                "radius_m": float(radius),
                "height_m": float(height),
                "placement_error_mm": float(1000 * np.linalg.norm(centre[:2] - [radius, ideal_y])),
                "tilt_deg": math.degrees(tilt),
                "failure": record.failure,
            }
        )
    return results


def force_metrics(rows: np.ndarray, columns: tuple[str, ...], can: int, reference_z: float) -> dict:
    """z force RMS error during force control and the peak contact force (truth, tared at contact start),
    from log rows with the named ``columns`` (can, paper_state, true_fx, true_fy, true_fz)."""
    can_at, state_at = columns.index("can"), columns.index("paper_state")
    true_force = [columns.index(name) for name in ("true_fx", "true_fy", "true_fz")]
    mine = rows[rows[:, can_at] == can]
    contact = mine[(mine[:, state_at] >= 3) & (mine[:, state_at] <= 5)]
    if not len(contact):
        return {"force_rms_error_n": None, "peak_force_n": None}
    forces = contact[:, true_force] - contact[0, true_force]
    controlled = forces[contact[:, state_at] >= 4]
    rms = float(np.sqrt(np.mean((controlled[:, 2] - reference_z) ** 2))) if len(controlled) else None
    return {"force_rms_error_n": rms, "peak_force_n": float(np.linalg.norm(forces, axis=1).max())}
