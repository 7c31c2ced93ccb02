"""The README's task in a few lines: hold the TCP over the shelf's corner while the base drives.

The paper's chain: f1 at the plate's inner corner (on the base), f2 at the tool centre point; the
base pose is the uncertainty coordinate chi_u, here driven along x at 0.1 m/s as an estimator would
report it. Each cycle the controller computes A and B of A qdot = yd_dot + B chi_u_dot, runs the
constraint controllers and solves for the arm's joint velocities; the feed-forward B chi_u_dot
keeps the TCP on its reference while the base moves under it.

    python examples/task_in_a_few_lines.py
"""

import math

import numpy as np

from mobitasc.robots import ARM_JOINTS, BASE_JOINTS, load_arrangement
from mobitasc.task import ForceConstraint, ImpedanceConstraint, PIConstraint, TaskController, TaskSpec

robot = load_arrangement("arm_fixed")  # or load_urdf("my_robot.urdf")
spec = TaskSpec(
    robot,
    o1="plate",
    f1="plate_corner",
    o2="link_7_l",
    f2="tcp_l",
    controlled_joints=ARM_JOINTS,  # q: what the solver commands
    uncertain_joints=BASE_JOINTS,
)  # chi_u: the base pose, from the estimator
controller = TaskController(spec)  # solver="qp" adds joint limits
for name, ref in zip("xyz", (0.10, 0.10, 0.15)):
    controller.constraints.set(name, ImpedanceConstraint(M=1.0, D=20.0, K=100.0, reference=ref))
for name, ref in zip(("phi", "theta", "psi"), (0.0, 0.0, math.pi)):
    controller.constraints.set(name, PIConstraint(kp=10.0, ki=1.0, reference=ref))

q = np.deg2rad([-33.8, -15.5, 68.0, 22.2, -108.9, -24.5, -42.1])
base_pose, base_rate, dt = np.array([0.42, 0.22, 0.0]), np.array([0.1, 0.0, 0.0]), 0.004
for _ in range(500):  # 2 s: the base drives 0.2 m
    result = controller.step(q, base_pose, base_rate, force=None, dt=dt)
    q += result.qdot * dt  # or send result.qdot to the robot
    base_pose += base_rate * dt
error = np.abs(result.y[:3] - (0.10, 0.10, 0.15)).max()
print(f"TCP in f1 after 2 s of base motion: {np.round(result.y[:3], 4)} (largest error {1000 * error:.2f} mm)")

# Switch a constraint at run time, e.g. regulate the z contact force (on f2) to 5 N:
controller.constraints.set("z", ForceConstraint(force_reference=5.0, M=1.0, D=400.0))
force = np.zeros(6)
force[2] = 4.0  # the generalized force the environment puts on f2 along each output
result = controller.step(q, base_pose, base_rate, force=force, dt=dt)
print(f"z velocity asked at 4 N against the 5 N reference: {result.yd_dot[2]:+.4f} m/s (pressing harder)")
