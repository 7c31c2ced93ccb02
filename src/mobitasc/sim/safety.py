"""What an episode did to the robot and the cans, from the simulator's truth (never the controller's view).

:class:`SafetyMonitor` looks at the world once per control period (at its end, the last physics
step's contacts): the net contact force that the environment puts on the robot (the arm's links
and the can it holds; the weld that holds the can is not a contact) and the arm joints at their
position limits. :meth:`SafetyMonitor.metrics` adds the cans lost at the end and the faults the
episode had, for the episode's metrics and a campaign's ``unsafe`` and ``cans_lost`` counts.
"""

from __future__ import annotations

import math

import mujoco
import numpy as np

from mobitasc.jit import choose
from mobitasc.robots import ARM_JOINTS
from mobitasc.sim._kernels import contact_force_kernel, joint_limit_kernel, robot_contact_force_kernel
from mobitasc.sim.scene import ARM_BITS

JOINT_LIMIT_TOLERANCE = 1e-3  # rad: a joint this close to its limit is at it
ON_PLATE_MARGIN = 0.01  # m beyond the inner square that still counts as on the plate
STAND_TOLERANCE = 0.01  # m a can may have moved on the stand and still stand where it was


def joint_limit_hits(qpos, address, lower, upper, at_limit):
    """How many joints (qpos addresses) came to a limit since the last call (at_limit updated)."""
    q = qpos[address]
    now = (q <= lower) | (q >= upper)
    hits = int(np.count_nonzero(now & ~at_limit))
    at_limit[:] = now
    return hits


def contact_force(efc_address, dim, friction, efc_force, i, pyramidal, out):
    """Contact i's force in its contact frame (normal, two tangents) into out, as mj_contactForce gives it.

    A pyramidal cone's rows are pairs of edges (normal + mu t, normal - mu t) per tangent: the
    normal is the sum of all of them, each tangent mu times the difference of its pair.
    """
    out[:] = 0.0
    adr, cdim = efc_address[i], dim[i]
    if adr < 0:
        return out
    if pyramidal and cdim > 1:
        edges = efc_force[adr : adr + 2 * (cdim - 1)]
        tangents = min(cdim - 1, 2)
        out[0] = np.sum(edges)
        out[1 : 1 + tangents] = (edges[0 : 2 * tangents : 2] - edges[1 : 2 * tangents : 2]) * friction[i, :tangents]
    else:
        rows = min(cdim, 3)
        out[:rows] = efc_force[adr : adr + rows]
    return out


def robot_contact_force(geom, efc_address, dim, friction, frame, efc_force, n, robot, held, pyramidal):
    """Norm of the net contact force on the robot (robot geoms and geom ``held``, -1 for none) from the rest.

    Each contact's force, turned into the world (the frame's rows are the contact axes) and signed
    as the force on the robot (+ where the robot is geom2); contacts of the robot with itself and
    of the rest with the rest are left out.
    """
    total = np.zeros(3)
    force = np.empty(3)
    for i in range(n):
        first, second = (bool(robot[g]) or g == held for g in geom[i])
        if first == second:
            continue
        world = frame[i].reshape(3, 3).T @ _contact_force(efc_address, dim, friction, efc_force, i, pyramidal, force)
        total += world if second else -world
    return math.sqrt(total @ total)


_joint_limit_hits = choose(joint_limit_kernel, joint_limit_hits)
_contact_force = choose(contact_force_kernel, contact_force)
_robot_contact_force = choose(robot_contact_force_kernel, robot_contact_force)


class SafetyMonitor:
    """Largest true contact force on the robot and joint-limit hits over an episode."""

    def reset(self, world) -> None:
        m = world.model
        self._arm_geoms = (m.geom_contype == ARM_BITS[0]) & (m.geom_conaffinity == ARM_BITS[1])
        self._pyramidal = m.opt.cone == mujoco.mjtCone.mjCONE_PYRAMIDAL
        arm = world.robot.joint_indices(ARM_JOINTS)
        self._q_address = np.asarray(world.scene.arm_qpos, np.intp)
        self._lower = world.robot.position_lower[arm] + JOINT_LIMIT_TOLERANCE
        self._upper = world.robot.position_upper[arm] - JOINT_LIMIT_TOLERANCE
        self._at_limit = np.zeros(len(arm), bool)
        self.max_force = 0.0  # N
        self.max_force_time: float | None = None
        self.joint_limit_hits = 0  # times a joint came to its limit (entering, not periods spent there)

    def observe(self, world) -> None:
        d = world.data
        self.joint_limit_hits += _joint_limit_hits(d.qpos, self._q_address, self._lower, self._upper, self._at_limit)
        n = d.ncon
        if not n:
            return
        contact = d.contact
        held = -1 if world.held_can is None else int(world.scene.can_geom[world.held_can])
        # The robot's contacts against the rest (not against itself), their forces as
        # mj_contactForce gives them, into the world and signed as the force on the robot.
        magnitude = _robot_contact_force(
            contact.geom,
            contact.efc_address,
            contact.dim,
            contact.friction,
            contact.frame,
            d.efc_force,
            n,
            self._arm_geoms,
            held,
            self._pyramidal,
        )
        if magnitude > self.max_force:
            self.max_force, self.max_force_time = magnitude, world.time

    def cans_lost(self, world) -> list[int]:
        """Cans neither held, nor on the plate, nor standing where they started on the stand."""
        truth = world.truth()
        corner = truth.plate_corner
        inner = world.robot.plate_inner_size()
        lost = []
        for k, (position, can) in enumerate(zip(truth.can_positions, world.scene.cans)):
            if truth.held_can == k:
                continue
            local = corner[:3, :3].T @ (position - corner[:3, 3])
            on_plate = (
                -ON_PLATE_MARGIN <= local[0] <= inner + ON_PLATE_MARGIN
                and -ON_PLATE_MARGIN <= local[1] <= inner + ON_PLATE_MARGIN
                and 0.0 <= local[2] <= can.height
            )
            on_stand = np.linalg.norm(position - can.position) < STAND_TOLERANCE
            if not (on_plate or on_stand):
                lost.append(k)
        return lost

    def metrics(self, world, safety_force: float) -> dict:
        """The episode's safety metrics against the strategy's force limit (N)."""
        lost = self.cans_lost(world)
        return {
            "max_true_force_n": self.max_force,
            "max_true_force_t": self.max_force_time,
            "joint_limit_hits": self.joint_limit_hits,
            "unsafe": self.max_force > safety_force or self.joint_limit_hits > 0,
            "cans_lost": len(lost),
            "lost_cans": lost,
            "injected_faults": dict(world.injector.counts),
        }
