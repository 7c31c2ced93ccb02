"""How the scene looks: lights, textures, materials and colours, for the offscreen video only.

Everything here is visual: no geom, body or joint is added and no physical attribute is touched,
so a scene dressed this way simulates bit for bit as an undressed one. Without it MuJoCo draws
every geom in its default grey under the headlight alone, and the frames come out dark grey.
"""

from __future__ import annotations

import mujoco

# Materials by part: (rgba, specular, shininess, reflectance).
_MATERIALS = {
    "arm": ((0.86, 0.87, 0.89, 1.0), 0.5, 0.6, 0.0),  # ABB's light grey
    "tool": ((0.15, 0.15, 0.17, 1.0), 0.3, 0.3, 0.0),  # the suction cup and the F/T sensor, dark
    "base": ((0.16, 0.33, 0.62, 1.0), 0.3, 0.4, 0.0),
    "plate": ((0.72, 0.74, 0.78, 1.0), 0.8, 0.8, 0.0),  # brushed aluminium
    "stand": ((0.55, 0.38, 0.22, 1.0), 0.1, 0.2, 0.0),  # wood
}
# One colour per can, so that each can is told apart in the video (cycled past the sixth).
_CAN_COLOURS = (
    (0.85, 0.16, 0.14, 1.0),
    (0.96, 0.62, 0.08, 1.0),
    (0.18, 0.62, 0.30, 1.0),
    (0.55, 0.25, 0.70, 1.0),
    (0.10, 0.60, 0.75, 1.0),
    (0.90, 0.40, 0.60, 1.0),
)
_TOOL_BODIES = ("tool_l", "ft_body")


def _part(body: str, arm_links: set[str]) -> str | None:
    """The material of a URDF body's geoms, None for a body left in MuJoCo's default look."""
    if body in _TOOL_BODIES:
        return "tool"
    if body in arm_links:
        return "arm"
    if body == "base_link":
        return "base"
    if body == "plate":
        return "plate"
    return None


def dress_scene(spec: mujoco.MjSpec, arm_links: set[str]) -> None:
    """Give ``spec`` (before it compiles) its sky, floor, lights and the parts' materials."""
    spec.visual.headlight.ambient = [0.25, 0.25, 0.25]
    spec.visual.headlight.diffuse = [0.35, 0.35, 0.35]
    spec.visual.headlight.specular = [0.1, 0.1, 0.1]
    spec.visual.quality.shadowsize = 1024
    spec.visual.rgba.haze = [0.80, 0.85, 0.92, 1.0]
    spec.visual.map.force = 0.01  # m per N: the 3.4 N of a resting can is a 3 cm arrow

    spec.add_texture(
        name="sky",
        type=mujoco.mjtTexture.mjTEXTURE_SKYBOX,
        builtin=mujoco.mjtBuiltin.mjBUILTIN_GRADIENT,
        rgb1=[0.62, 0.74, 0.90],
        rgb2=[0.95, 0.96, 0.98],
        width=256,
        height=256,
    )
    spec.add_texture(
        name="floor_tiles",
        type=mujoco.mjtTexture.mjTEXTURE_2D,
        builtin=mujoco.mjtBuiltin.mjBUILTIN_CHECKER,
        rgb1=[0.78, 0.78, 0.76],
        rgb2=[0.66, 0.66, 0.64],
        mark=mujoco.mjtMark.mjMARK_EDGE,
        markrgb=[0.5, 0.5, 0.5],
        width=256,
        height=256,
    )
    floor_material = spec.add_material(name="floor", texrepeat=[10.0, 10.0])
    floor_material.textures[mujoco.mjtTextureRole.mjTEXROLE_RGB] = "floor_tiles"
    for name, (rgba, specular, shininess, reflectance) in _MATERIALS.items():
        spec.add_material(name=name, rgba=rgba, specular=specular, shininess=shininess, reflectance=reflectance)

    # A lamp above the workspace for the shadows (a spot: a directional light's shadow map spans
    # the whole 10 m floor and its texels stripe it), and a fill light so nothing is black.
    spec.worldbody.add_light(
        name="lamp",
        type=mujoco.mjtLightType.mjLIGHT_SPOT,
        pos=[-0.6, -0.8, 2.5],
        dir=[0.25, 0.3, -1.0],
        cutoff=50.0,
        exponent=2.0,
        attenuation=[1.0, 0.0, 0.0],
        diffuse=[0.65, 0.65, 0.62],
        specular=[0.3, 0.3, 0.3],
        ambient=[0.15, 0.15, 0.15],
        castshadow=True,
    )
    spec.worldbody.add_light(
        name="fill",
        type=mujoco.mjtLightType.mjLIGHT_DIRECTIONAL,
        pos=[0.0, 0.0, 3.0],
        dir=[-0.5, -0.3, -0.6],
        diffuse=[0.3, 0.3, 0.32],
        specular=[0.0, 0.0, 0.0],
        castshadow=False,
    )

    for geom in spec.geoms:
        if geom.name == "floor":
            geom.material = "floor"
        elif geom.name.startswith("pick_stand") or geom.name == "shelf_stand":
            geom.material = "stand"
        elif geom.name.startswith("can_"):
            geom.rgba = _CAN_COLOURS[int(geom.name.removeprefix("can_")) % len(_CAN_COLOURS)]
        else:
            part = _part(geom.parent.name, arm_links)
            if part is not None:
                geom.material = part
