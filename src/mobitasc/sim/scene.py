"""The MuJoCo scene, built with MjSpec from the same URDF the controller loads (one source of truth).

Every URDF link becomes a MuJoCo body of the same name (fixed joints give jointless child bodies,
so every frame the controller uses exists in the simulation too); revolute and prismatic joints
become hinges and slides. Collision geometry is the URDF's collision geometry. Added around the
robot: the floor (at the ``odom`` frame's height), the pick-up stand with the cans drawn for the
episode, a stand under the shelf where the shelf stands in the world (``arm_on_base``), the arm's
joint servos (position actuators, see :mod:`mobitasc.sim.servo`), a force/torque site on the plate
and one (inactive) weld per can for the vacuum gripper.

Collision filtering, by contype/conaffinity bits (MuJoCo collides a pair when
``ct1 & ca2 or ct2 & ca1``): arm links ct=1 ca=0, environment (floor, stands, base, shelf) ct=2
ca=1, cans ct=1 ca=3. So the arm hits cans and the environment but not itself, cans hit
everything, and the environment never collides with itself (the base driving past the stand
must not push against it). A held can gets ca=2 so that it stops touching the tool and the arm.
"""

from __future__ import annotations

import dataclasses
import math
import xml.etree.ElementTree as ET

import mujoco
import numpy as np

from mobitasc.errors import SimConfigError
from mobitasc.fields import bounded, check_fields
from mobitasc.robots import ARM_JOINTS, BASE_JOINTS, Robot
from mobitasc.sim.appearance import dress_scene
from mobitasc.sim.validate import check_pair

ARM_BITS = (1, 0)
ENV_BITS = (2, 1)
CAN_BITS = (1, 3)
HELD_CAN_CONAFFINITY = 2
GRAVITY = 9.81

# Names of the bodies and sites the world refers to.
TOOL_BODY = "tool_l"
TCP_BODY = "tcp_l"
PLATE_BODY = "plate"
FT_SITE = "ft_site"
ARM_ROOT = "yumi_body"


@dataclasses.dataclass(frozen=True)
class CanConfig:
    """The cans standing on the pick-up stand; radius and height are drawn per episode (uniform)."""

    count: int = bounded(3, 1, 6, "", "cans in a row on the stand")
    radius_range: tuple[float, float] = bounded((0.030, 0.040), 0.02, 0.05, "m", "(min, max) of the drawn radius")
    height_range: tuple[float, float] = bounded((0.09, 0.13), 0.05, 0.20, "m", "(min, max) of the drawn height")
    mass: float = bounded(0.35, 0.0, 2.0, "kg", "each can", low_open=True)
    spacing: float = bounded(
        0.09, 0.0, 1.0, "m", "between can axes along x, at least twice the largest radius plus 5 mm", low_open=True
    )
    friction: float = bounded(0.8, 0.0, 2.0, "", "sliding friction coefficient", low_open=True)

    def __post_init__(self):
        check_fields(self, "cans", SimConfigError)
        check_pair("cans.radius_range", self.radius_range)
        check_pair("cans.height_range", self.height_range)
        closest = 2 * self.radius_range[1] + 0.005
        if self.spacing < closest:
            raise SimConfigError(
                f"cans.spacing: {self.spacing!r} is not allowed; expected at least {closest:g} m (twice the largest radius plus 5 mm)"
            )


@dataclasses.dataclass(frozen=True)
class StandConfig:
    """The pick-up stand: a small table the cans stand on, placed relative to the arm's mounting frame.

    The default lies beside the driving base and shelf (on the default figure-eight the base box
    reaches y = 0.54 and the plate y = 0.42) and inside the arm's reach: TCP poses pointing straight
    down at the can tops (x 0.18-0.38, z 0.14-0.19) solve with joint margins above 25 degrees.
    """

    center: tuple[float, float] = bounded((0.28, 0.60), -1.0, 1.0, "m", "top centre (x, y) in the arm mounting frame")
    top: float = bounded(0.05, -0.3, 0.3, "m", "top surface height above the arm mounting surface")
    size: tuple[float, float] = bounded((0.32, 0.09), 0.0, 1.0, "m", "top extent (x, y)", low_open=True)
    thickness: float = bounded(0.02, 0.0, 0.1, "m", "top slab thickness", low_open=True)

    def __post_init__(self):
        check_fields(self, "stand", SimConfigError)


@dataclasses.dataclass(frozen=True)
class SceneConfig:
    """Physics options and the parts of the scene that are not in the robot description."""

    # 2 ms: the F/T ripple, contact forces and episode metrics stay those of 1 ms at half the cost.
    timestep: float = bounded(0.002, 0.0, 0.002, "s", "physics step", low_open=True)
    arm_kp: float = bounded(400.0, 0.0, 1e5, "N m/rad", "joint position servo stiffness", low_open=True)
    arm_kv: float = bounded(40.0, 0.0, 1e4, "N m s/rad", "joint servo damping (of absolute velocity)", low_open=True)
    arm_armature: float = bounded(0.05, 0.0, 10.0, "kg m^2", "reflected rotor inertia per arm joint")
    # The base is a prescribed motion: this armature makes contact forces of a few newtons move it
    # by next to nothing while the drive imposes its acceleration (see base_drive). Not more: the
    # solver's tolerance scales with the model's mean inertia, and at 1e6 the contact forces (the F/T
    # reading of a resting can) turn noisy, 0.08 N std against 0.7 mN.
    base_armature: float = bounded(1e4, 1e2, 1e5, "kg or kg m^2", "the base joints' armature")
    plate_friction: float = bounded(0.6, 0.0, 2.0, "", "friction of plate, borders and stand", low_open=True)
    cans: CanConfig = CanConfig()
    stand: StandConfig = StandConfig()

    def __post_init__(self):
        check_fields(self, "scene", SimConfigError)


@dataclasses.dataclass(frozen=True)
class CanSpec:
    """One can of the episode: its size and where it stands at the start (world frame)."""

    radius: float
    height: float
    mass: float
    position: np.ndarray  # centre of the cylinder, m


@dataclasses.dataclass
class Scene:
    """A compiled scene and the indices the world needs, looked up once."""

    model: mujoco.MjModel
    robot: Robot
    arrangement: str
    cans: tuple[CanSpec, ...]
    arm_qpos: np.ndarray  # qpos addresses of the arm joints, ARM_JOINTS order
    arm_dof: np.ndarray
    base_qpos: np.ndarray  # qpos addresses of base_x, base_y, base_yaw
    base_dof: np.ndarray
    arm_actuators: np.ndarray  # actuator ids, ARM_JOINTS order
    link_body: dict[str, int]  # URDF link name -> body id
    can_body: tuple[int, ...]
    can_geom: tuple[int, ...]
    can_qpos: tuple[int, ...]  # qpos address of each can's free joint
    can_weld: tuple[int, ...]  # equality id of the weld tool <-> can
    plate_body: int
    ft_site: int
    tool_body: int
    tcp_body: int
    tcp_in_tool: np.ndarray  # TCP position in the tool body frame (the weld anchor)
    floor_height: float  # world z of the floor


def rpy_quat(rpy) -> np.ndarray:
    """MuJoCo quaternion (w, x, y, z) of URDF roll-pitch-yaw: R = Rz(yaw) Ry(pitch) Rx(roll)."""
    r, p, y = (0.5 * float(a) for a in rpy)
    cr, sr, cp, sp, cy, sy = (
        math.cos(r),
        math.sin(r),
        math.cos(p),
        math.sin(p),
        math.cos(y),
        math.sin(y),
    )
    return np.array(
        [
            cr * cp * cy + sr * sp * sy,
            sr * cp * cy - cr * sp * sy,
            cr * sp * cy + sr * cp * sy,
            cr * cp * sy - sr * sp * cy,
        ]
    )


def _origin(element) -> tuple[np.ndarray, np.ndarray]:
    origin = element.find("origin") if element is not None else None
    if origin is None:
        return np.zeros(3), np.array([1.0, 0.0, 0.0, 0.0])
    xyz = np.array([float(v) for v in origin.get("xyz", "0 0 0").split()])
    return xyz, rpy_quat([float(v) for v in origin.get("rpy", "0 0 0").split()])


def _add_urdf_geometry(body, link, bits) -> None:
    for collision in link.findall("collision"):
        pos, quat = _origin(collision)
        shape = collision.find("geometry")[0]
        geom = body.add_geom(pos=pos, quat=quat)
        if shape.tag == "box":
            geom.type = mujoco.mjtGeom.mjGEOM_BOX
            geom.size = 0.5 * np.array([float(v) for v in shape.get("size").split()])
        elif shape.tag == "cylinder":
            geom.type = mujoco.mjtGeom.mjGEOM_CYLINDER
            geom.size = [
                float(shape.get("radius")),
                0.5 * float(shape.get("length")),
                0.0,
            ]
        elif shape.tag == "sphere":
            geom.type = mujoco.mjtGeom.mjGEOM_SPHERE
            geom.size = [float(shape.get("radius")), 0.0, 0.0]
        else:
            raise SimConfigError(f"link {link.get('name')!r}: collision geometry {shape.tag!r} is not supported")
        geom.contype, geom.conaffinity = bits
        # Collision geometry has no mass of its own: the URDF inertial is the link's mass.
        geom.mass = 0.0


def _set_inertial(body, link) -> None:
    inertial = link.find("inertial")
    if inertial is None:
        return
    pos, quat = _origin(inertial)
    i = inertial.find("inertia")
    body.explicitinertial = True
    body.mass = float(inertial.find("mass").get("value"))
    body.ipos = pos
    body.iquat = quat
    body.fullinertia = [float(i.get(k, "0")) for k in ("ixx", "iyy", "izz", "ixy", "ixz", "iyz")]


def _descendants(children: dict[str, list], root: str) -> set[str]:
    out, todo = set(), [root]
    while todo:
        link = todo.pop()
        out.add(link)
        todo.extend(child for _, child in children.get(link, ()))
    return out


def draw_cans(config: SceneConfig, rng: np.random.Generator, stand_origin: np.ndarray) -> tuple[CanSpec, ...]:
    """Can sizes for the episode and their places in a row along x on the stand top."""
    cans = []
    count = config.cans.count
    for index in range(count):
        radius = float(rng.uniform(*config.cans.radius_range))
        height = float(rng.uniform(*config.cans.height_range))
        x = config.stand.center[0] + (index - 0.5 * (count - 1)) * config.cans.spacing
        top = stand_origin[2] + config.stand.top
        position = np.array(
            [
                stand_origin[0] + x,
                stand_origin[1] + config.stand.center[1],
                top + 0.5 * height,
            ]
        )
        cans.append(CanSpec(radius, height, config.cans.mass, position))
    return tuple(cans)


def build_scene(robot: Robot, arrangement: str, config: SceneConfig, rng: np.random.Generator) -> Scene:
    """Compile the scene of ``robot`` (a loaded arrangement) with cans drawn from ``rng``."""
    root = ET.fromstring(robot.urdf)
    links = {link.get("name"): link for link in root.findall("link")}
    children: dict[str, list] = {}
    for joint in root.findall("joint"):
        children.setdefault(joint.find("parent").get("link"), []).append((joint, joint.find("child").get("link")))
    arm_links = _descendants(children, ARM_ROOT) - {ARM_ROOT}

    spec = mujoco.MjSpec()
    spec.modelname = f"mobitasc_{arrangement}"
    spec.compiler.degree = False
    spec.option.timestep = config.timestep
    spec.option.integrator = mujoco.mjtIntegrator.mjINT_IMPLICITFAST
    # Elliptic friction cones: with pyramidal ones a can sliding on the plate under a steady push
    # bounces off it for single steps (about 2 % of them: zero contact force, then a spike).
    spec.option.cone = mujoco.mjtCone.mjCONE_ELLIPTIC
    # Several contact points between flat faces (a can on the plate), otherwise the can rocks:
    # MuJoCo 4 has multi-CCD on by default (a disable flag); make sure it stays on.
    spec.option.disableflags &= ~int(mujoco.mjtDisableBit.mjDSBL_MULTICCD)
    spec.option.gravity = [0.0, 0.0, -GRAVITY]

    # Walk the URDF tree from the world link; each link is a body.
    todo = [("world", spec.worldbody)]
    while todo:
        parent_name, parent_body = todo.pop()
        for joint, child in children.get(parent_name, ()):
            pos, quat = _origin(joint)
            body = parent_body.add_body(name=child, pos=pos, quat=quat)
            link = links[child]
            _set_inertial(body, link)
            kind = joint.get("type")
            if kind in ("revolute", "prismatic", "continuous"):
                axis = joint.find("axis")
                mj_joint = body.add_joint(name=joint.get("name"))
                mj_joint.type = mujoco.mjtJoint.mjJNT_SLIDE if kind == "prismatic" else mujoco.mjtJoint.mjJNT_HINGE
                mj_joint.axis = [float(v) for v in (axis.get("xyz") if axis is not None else "1 0 0").split()]
                limit = joint.find("limit")
                is_base = joint.get("name") in BASE_JOINTS
                if limit is not None and kind != "continuous" and not is_base:
                    mj_joint.limited = mujoco.mjtLimited.mjLIMITED_TRUE
                    mj_joint.range = [
                        float(limit.get("lower")),
                        float(limit.get("upper")),
                    ]
                else:
                    mj_joint.limited = mujoco.mjtLimited.mjLIMITED_FALSE
                mj_joint.armature = config.base_armature if is_base else config.arm_armature
            elif kind != "fixed":
                raise SimConfigError(f"joint {joint.get('name')!r}: type {kind!r} is not supported")
            in_arm = child in arm_links
            if in_arm:
                # ABB's servo compensates gravity with its own model: the links weigh nothing to it.
                body.gravcomp = 1.0
            _add_urdf_geometry(body, link, ARM_BITS if in_arm else ENV_BITS)
            todo.append((child, body))

    # Fixed frames of the description, at qpos = 0 (the world-fixed parts do not move).
    q0 = robot.neutral()
    floor_height = float(robot.frame_pose(q0, "odom").translation[2])
    arm_mount = robot.frame_pose(q0, ARM_ROOT).translation.copy()

    floor = spec.worldbody.add_geom(name="floor", type=mujoco.mjtGeom.mjGEOM_PLANE, size=[5.0, 5.0, 0.1])
    floor.pos = [0.0, 0.0, floor_height]
    floor.contype, floor.conaffinity = ENV_BITS

    stand = config.stand
    stand_body = spec.worldbody.add_body(name="pick_stand")
    top_z = arm_mount[2] + stand.top
    top = stand_body.add_geom(name="pick_stand_top", type=mujoco.mjtGeom.mjGEOM_BOX)
    top.size = [0.5 * stand.size[0], 0.5 * stand.size[1], 0.5 * stand.thickness]
    top.pos = [
        arm_mount[0] + stand.center[0],
        arm_mount[1] + stand.center[1],
        top_z - 0.5 * stand.thickness,
    ]
    leg_height = top_z - stand.thickness - floor_height
    if leg_height > 0.0:
        leg = stand_body.add_geom(name="pick_stand_leg", type=mujoco.mjtGeom.mjGEOM_BOX)
        leg.size = [0.03, 0.03, 0.5 * leg_height]
        leg.pos = [top.pos[0], top.pos[1], floor_height + 0.5 * leg_height]
    for geom in stand_body.geoms:
        geom.contype, geom.conaffinity = ENV_BITS
        geom.friction = [config.plate_friction, 0.005, 0.0001]

    shelf_mount = spec.body("shelf_mount")
    if shelf_mount.parent.name == "world":
        # The shelf stands in the world (arm_on_base): a column carries it from the floor.
        mount_z = float(robot.frame_pose(q0, "shelf_mount").translation[2]) - floor_height
        column = spec.worldbody.add_geom(name="shelf_stand", type=mujoco.mjtGeom.mjGEOM_BOX)
        mount_xy = robot.frame_pose(q0, "shelf_mount").translation[:2]
        column.size = [0.1, 0.1, 0.5 * mount_z]
        column.pos = [mount_xy[0], mount_xy[1], floor_height + 0.5 * mount_z]
        column.contype, column.conaffinity = ENV_BITS
    for geom in spec.body(PLATE_BODY).geoms:
        geom.friction = [config.plate_friction, 0.005, 0.0001]
    spec.body(PLATE_BODY).add_site(name=FT_SITE)

    cans = draw_cans(config, rng, arm_mount)
    tcp_in_tool, _ = _origin(next(j for j, c in children[TOOL_BODY] if c == TCP_BODY))
    for index, can in enumerate(cans):
        body = spec.worldbody.add_body(name=f"can_{index}", pos=can.position)
        body.add_freejoint(name=f"can_{index}_free")
        geom = body.add_geom(name=f"can_{index}", type=mujoco.mjtGeom.mjGEOM_CYLINDER)
        geom.size = [can.radius, 0.5 * can.height, 0.0]
        geom.mass = can.mass
        geom.contype, geom.conaffinity = CAN_BITS
        geom.friction = [config.cans.friction, 0.005, 0.0001]
        weld = spec.add_equality(name=f"grip_{index}", type=mujoco.mjtEq.mjEQ_WELD)
        weld.objtype = mujoco.mjtObj.mjOBJ_BODY
        weld.name1, weld.name2 = f"can_{index}", TOOL_BODY
        weld.active = False
        # Anchor at the tool origin: the translational rows carry the resultant holding force.
        weld.data[0:3] = 0.0

    for name in ARM_JOINTS:
        actuator = spec.add_actuator(name=f"servo_{name}", target=name, trntype=mujoco.mjtTrn.mjTRN_JOINT)
        actuator.set_to_position(kp=config.arm_kp, kv=config.arm_kv)

    dress_scene(spec, arm_links)
    model = spec.compile()
    ids = _Ids(model)
    return Scene(
        model=model,
        robot=robot,
        arrangement=arrangement,
        cans=cans,
        arm_qpos=ids.qpos(ARM_JOINTS),
        arm_dof=ids.dof(ARM_JOINTS),
        base_qpos=ids.qpos(BASE_JOINTS),
        base_dof=ids.dof(BASE_JOINTS),
        arm_actuators=np.array([model.actuator(f"servo_{n}").id for n in ARM_JOINTS]),
        link_body={name: model.body(name).id for name in links if name != "world"},
        can_body=tuple(model.body(f"can_{i}").id for i in range(len(cans))),
        can_geom=tuple(model.geom(f"can_{i}").id for i in range(len(cans))),
        can_qpos=tuple(int(model.jnt_qposadr[model.joint(f"can_{i}_free").id]) for i in range(len(cans))),
        can_weld=tuple(model.equality(f"grip_{i}").id for i in range(len(cans))),
        plate_body=model.body(PLATE_BODY).id,
        ft_site=model.site(FT_SITE).id,
        tool_body=model.body(TOOL_BODY).id,
        tcp_body=model.body(TCP_BODY).id,
        tcp_in_tool=tcp_in_tool,
        floor_height=floor_height,
    )


class _Ids:
    def __init__(self, model: mujoco.MjModel):
        self.model = model

    def qpos(self, names) -> np.ndarray:
        return np.array([self.model.jnt_qposadr[self.model.joint(n).id] for n in names], dtype=int)

    def dof(self, names) -> np.ndarray:
        return np.array([self.model.jnt_dofadr[self.model.joint(n).id] for n in names], dtype=int)
