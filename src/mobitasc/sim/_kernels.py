"""The simulator's compiled kernels (numba), the scalar twins of the numpy definitions.

Besides MuJoCo's own steps, a control period is a few dozen flops on 3- and 7-vectors spread over
the servo, the base path, the sensors, the gripper and the safety monitor; as numpy calls each
costs ~1 us of interpreter overhead, which made the Python side cost more than the physics. Each
kernel here does one piece in one call. The modules that own the mathematics (sim.servo,
sim.paths, sim.sensors, sim.gripper, sim.step_inputs, sim.world, sim.safety) write each piece as a
numpy definition beside the name that selects between the two (:func:`mobitasc.jit.choose`), and
call that name; tests/sim/test_kernels.py compares every pair on random inputs. The arithmetic
here is the same, operation for operation, as the numpy code it replaced, so episodes stay the
same bit for bit. The products that numpy hands to BLAS (3x3 matrix-vector products, dots) are
np.dot here: numba calls BLAS too (scipy's OpenBLAS build, numpy has its own), whose fused
multiply-adds a plain loop would not reproduce. numpy's arctan2 is not libm's either: it stays in
numpy (sim.sensors). ``cache=True`` keeps the compiled code between processes.
"""

from __future__ import annotations

import math

import numpy as np

from mobitasc.jit import compiled


@compiled
def servo_kernel(ref, queue, head, limits, fractions, dv, period, ff, velocity, setpoint, rows):
    """One period of JointServo.set_reference on ``ref`` (overwritten): returns (non-finite count, head).

    limits rows: lower, upper, velocity limit. The clips are numpy's maximum then minimum.
    """
    n = ref.size
    bad = 0
    for j in range(n):
        if not math.isfinite(ref[j]):
            ref[j] = 0.0
            bad += 1
    if queue.shape[0]:
        # Ring buffer: the reference sent delay_cycles periods ago comes out now.
        for j in range(n):
            ref[j], queue[head, j] = queue[head, j], ref[j]
        head = (head + 1) % queue.shape[0]
    for j in range(n):
        vmax = limits[2, j]
        target = min(max(ref[j], -vmax), vmax)
        v = min(max(target, velocity[j] - dv), velocity[j] + dv)
        start = setpoint[j]
        # Integrate and keep inside the limits; at a limit the velocity that remains is what fits.
        end = min(max(start + v * period, limits[0, j]), limits[1, j])
        v = (end - start) / period
        velocity[j] = v
        setpoint[j] = end
        step = v * period
        base = start + ff * v
        for k in range(rows.shape[0]):
            rows[k, j] = fractions[k] * step + base
    return bad, head


@compiled
def warp_kernel(t, start, ramp):
    """Eased time g(t) of the paths (a half-cosine ramp of the rate from 0 to 1 over ``ramp`` s after ``start``) and its first two derivatives."""
    tau = t - start
    if tau <= 0.0:
        return 0.0, 0.0, 0.0
    if tau < ramp:
        phase = math.pi * tau / ramp
        return (
            0.5 * tau - ramp / (2 * math.pi) * math.sin(phase),
            0.5 * (1 - math.cos(phase)),
            0.5 * math.pi / ramp * math.sin(phase),
        )
    return tau - 0.5 * ramp, 1.0, 0.0


@compiled
def random_path_kernel(t, start, ramp, offset, terms, shift, out):
    """RandomSmoothPath.state at t into out (3x3), plus ``shift`` on the pose row.

    terms: (5, 3, n) frequencies w, phases, amplitudes A, A w and A w^2 per coordinate.
    """
    g, dg, ddg = warp_kernel(t, start, ramp)
    dg2 = dg * dg
    for i in range(3):
        position = offset[i]
        rate = 0.0
        curvature = 0.0
        for k in range(terms.shape[2]):
            arg = terms[0, i, k] * g + terms[1, i, k]
            s = math.sin(arg)
            position += terms[2, i, k] * s
            rate += terms[3, i, k] * math.cos(arg)
            curvature += terms[4, i, k] * s
        out[0, i] = position + shift[i]
        out[1, i] = rate * dg
        out[2, i] = rate * ddg - curvature * dg2


@compiled
def plate_wrench_kernel(cfrc, com, origin, rot_t, out):
    """The wrench the plate puts on the sensor into out (6), in the frame whose transposed rotation is rot_t.

    cfrc: the plate's cfrc_int row (torque about the subtree's centre of mass ``com``, then force),
    what the parent exerts on the plate; the sensor feels the opposite. Negated first, the force and
    its moment about the sensor origin, tau_o = tau_c + (c - o) x f; then both rotated.
    """
    r0, r1, r2 = com[0] - origin[0], com[1] - origin[1], com[2] - origin[2]
    force = np.empty(3)
    torque = np.empty(3)
    force[0], force[1], force[2] = -cfrc[3], -cfrc[4], -cfrc[5]
    torque[0] = -(cfrc[0] + (r1 * cfrc[5] - r2 * cfrc[4]))
    torque[1] = -(cfrc[1] + (r2 * cfrc[3] - r0 * cfrc[5]))
    torque[2] = -(cfrc[2] + (r0 * cfrc[4] - r1 * cfrc[3]))
    out[:3] = np.dot(rot_t, force)
    out[3:] = np.dot(rot_t, torque)
    return out


@compiled
def ft_kernel(wrench, params, draws, row):
    """An F/T reading: wrench + offset + noise * draws[row], rounded to ``step`` per axis (0: not rounded).

    params rows: offset, noise, step.
    """
    values = np.empty(6)
    for i in range(6):
        raw = wrench[i] + params[0, i] + params[1, i] * draws[row, i]
        step = params[2, i]
        # np.round rounds half to even, as rint does.
        values[i] = np.rint(raw / step) * step if step > 0.0 else raw
    return values


@compiled
def weld_force_kernel(efc_type, efc_id, efc_force, n, kind, weld):
    """Norm of the first (up to) three forces of the rows of constraint ``weld`` of type ``kind`` (0 for none)."""
    force = np.zeros(3)
    count = 0
    for r in range(n):
        if efc_type[r] == kind and efc_id[r] == weld:
            force[count] = efc_force[r]
            count += 1
            if count == 3:
                break
    return math.sqrt(np.dot(force, force))


@compiled
def cup_kernel(xpos, xmat, tcp_body, tool_body, can_bodies, half_heights, limits):
    """The first can whose top face is at the cup (-1 for none); limits: distance, offset, angle.

    Along the can's axis the TCP is within ``distance`` of the top face's centre, off the axis
    within ``offset``, and the tool axis points against the can's axis within ``angle``.
    """
    tcp = xpos[tcp_body]
    tool_axis = xmat[tool_body].reshape(3, 3)[:, 2].copy()
    for index in range(can_bodies.size):
        body = can_bodies[index]
        axis = xmat[body].reshape(3, 3)[:, 2].copy()
        offset = tcp - (xpos[body] + half_heights[index] * axis)
        along = np.dot(offset, axis)
        lateral_offset = offset - along * axis
        lateral = math.sqrt(np.dot(lateral_offset, lateral_offset))
        angle = math.acos(min(1.0, max(-1.0, -np.dot(tool_axis, axis))))
        if abs(along) <= limits[0] and lateral <= limits[1] and angle <= limits[2]:
            return index
    return -1


@compiled
def joint_limit_kernel(qpos, address, lower, upper, at_limit):
    """Joints (qpos addresses) that came to a limit since the last call (at_limit updated)."""
    hits = 0
    for j in range(address.size):
        q = qpos[address[j]]
        now = q <= lower[j] or q >= upper[j]
        if now and not at_limit[j]:
            hits += 1
        at_limit[j] = now
    return hits


@compiled
def contact_force_kernel(efc_address, dim, friction, efc_force, i, pyramidal, out):
    """Contact i's force in its contact frame into out (3), as mj_contactForce gives it (decoded for pyramidal cones)."""
    out[0] = out[1] = out[2] = 0.0
    adr, cdim = efc_address[i], dim[i]
    if adr < 0:
        return out
    if pyramidal and cdim > 1:
        normal = 0.0
        for e in range(2 * (cdim - 1)):
            normal += efc_force[adr + e]
        out[0] = normal
        for e in range(min(cdim - 1, 2)):
            out[1 + e] = (efc_force[adr + 2 * e] - efc_force[adr + 2 * e + 1]) * friction[i, e]
    else:
        for e in range(min(cdim, 3)):
            out[e] = efc_force[adr + e]
    return out


@compiled
def robot_contact_force_kernel(geom, efc_address, dim, friction, frame, efc_force, n, robot, held, pyramidal):
    """Norm of the net contact force on the robot (robot geoms and geom ``held``, -1 for none) from the rest.

    Each contact's force, turned into the world (the frame's rows are the contact axes) and signed
    as the force on the robot (+ where the robot is geom2), added in contact order.
    """
    total = np.zeros(3)
    force = np.empty(3)
    for i in range(n):
        g1, g2 = geom[i, 0], geom[i, 1]
        first = robot[g1] or g1 == held
        second = robot[g2] or g2 == held
        if first == second:  # not the robot, or the robot against itself
            continue
        contact_force_kernel(efc_address, dim, friction, efc_force, i, pyramidal, force)
        world = np.dot(frame[i].copy().reshape(3, 3).T, force)  # copied: MjContact rows are strided
        if second:
            for e in range(3):
                total[e] += world[e]
        else:
            for e in range(3):
                total[e] -= world[e]
    return math.sqrt(np.dot(total, total))


@compiled
def all_finite(values):
    """Whether every value is finite (np.isfinite(values).all(), without its two dispatches)."""
    for v in values.flat:
        if not math.isfinite(v):
            return False
    return True


@compiled
def any_greater(a, b):
    """Whether a[i] > b[i] for some i ((a > b).any(), without its two dispatches)."""
    for i in range(a.size):
        if a[i] > b[i]:
            return True
    return False


@compiled
def imu_true_kernel(state, mount, out):
    """(ax, ay, wz) of the IMU at ``mount`` (base frame) for the base state, into out (Imu.true_values)."""
    psi, w, alpha = state[0, 2], state[1, 2], state[2, 2]
    c, s = math.cos(psi), math.sin(psi)
    rx, ry = c * mount[0] - s * mount[1], s * mount[0] + c * mount[1]
    # a_point = a_origin + alpha z x r - w^2 r (planar rigid body), then into the base frame.
    ax = state[2, 0] - alpha * ry - w * w * rx
    ay = state[2, 1] + alpha * rx - w * w * ry
    out[0], out[1], out[2] = c * ax + s * ay, -s * ax + c * ay, w
    return out


@compiled
def imu_kernel(state, mount, bias, params, draws, row):
    """An IMU reading: true values + bias + noise * draws[row, :3]; then the bias walks by walk * draws[row, 3:].

    params rows: noise, walk.
    """
    values = imu_true_kernel(state, mount, np.empty(3))
    for i in range(3):
        values[i] = values[i] + bias[i] + params[0, i] * draws[row, i]
        bias[i] += params[1, i] * draws[row, 3 + i]
    return values


@compiled
def encoder_kernel(v, direction, steer, radii, settings, pinv, draws, row):
    """A wheel encoder reading (WheelEncoder.sample): the body twist from noisy, quantized wheel speeds and steering angles.

    v: (n, 2) wheel contact velocities, direction: their angles; steer (the steering angles, updated)
    as in WheelKinematics.wheel_states; true speeds from the true radii; draws[row]: the speeds'
    noise, then the angles'; settings: nominal radius, speed noise and step, steer noise and step.
    """
    radius, speed_noise, speed_step, steer_noise, steer_step = (
        settings[0],
        settings[1],
        settings[2],
        settings[3],
        settings[4],
    )
    n = steer.size
    measured = np.empty(2 * n)
    for i in range(n):
        speed = math.hypot(v[i, 0], v[i, 1]) / radius
        previous = steer[i]
        angle = direction[i] if speed > 1e-12 else previous
        # The angle nearest the previous one, modulo pi: turn at most 90 degrees, reverse the wheel instead.
        now = previous + np.remainder(angle - previous + 0.5 * np.pi, np.pi) - 0.5 * np.pi
        steer[i] = now
        speed = (speed if math.cos(now - angle) >= 0.0 else -speed) * (radius / radii[i])
        speed = speed + speed_noise * draws[row, i]
        if speed_step > 0.0:
            speed = np.rint(speed / speed_step) * speed_step  # np.round: half to even, as rint
        angle = now + steer_noise * draws[row, n + i]
        if steer_step > 0.0:
            angle = np.rint(angle / steer_step) * steer_step
        measured[2 * i] = speed * radius * math.cos(angle)
        measured[2 * i + 1] = speed * radius * math.sin(angle)
    return np.dot(pinv, measured)


@compiled
def log_kernel(out, time, wrench, state, tcp, corner, corner_rot_t):
    """SimWorld.log_sample into out (12): time, force, base pose and velocity, the TCP in the corner frame."""
    out[0] = time
    offset = np.empty(3)
    for i in range(3):
        out[1 + i] = wrench[i]
        out[4 + i] = state[0, i]
        offset[i] = tcp[i] - corner[i]
    out[7], out[8] = state[1, 0], state[1, 1]
    out[9:12] = np.dot(corner_rot_t, offset)
    return out


@compiled
def base_state_kernel(state, qpos, qvel, acc, qpos_address, dof_address):
    """The base's pose and velocity into qpos and qvel, its acceleration into the qacc-sized acc."""
    for i in range(3):
        qpos[qpos_address[i]] = state[0, i]
        qvel[dof_address[i]] = state[1, i]
        acc[dof_address[i]] = state[2, i]


@compiled
def step_kernel(state, qpos, qvel, acc, qpos_address, dof_address, ctrl, ctrl_address, rows, k):
    """base_state_kernel, and row k of the servo's controls into ctrl at ctrl_address."""
    base_state_kernel(state, qpos, qvel, acc, qpos_address, dof_address)
    for j in range(ctrl_address.size):
        ctrl[ctrl_address[j]] = rows[k, j]


@compiled
def base_force_kernel(mass_acc, bias, applied, dof_address):
    """applied = M a + bias on the base's rows."""
    for i in range(3):
        j = dof_address[i]
        applied[j] = mass_acc[j] + bias[j]
