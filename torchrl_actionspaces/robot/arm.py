"""The Kuka LBR iiwa 14 model: constants, and MjModels of arm + tool with or without a scene.

The arm is `assets/iiwa14.xml`; a tool (`assets/<tool>_tool.xml`) is fixed at its
`flange` site; a task scene (`assets/<task>_scene.xml`) is appended after the robot so
that the arm's 7 joints are always qpos[0:7] and qvel[0:7].
"""

from __future__ import annotations

import xml.etree.ElementTree as ET
from pathlib import Path

import mujoco
import numpy as np

from torchrl_actionspaces.errors import InputError

ASSETS = Path(__file__).parent / "assets"
TOOLS = ("peg", "hammer")
TOOL_SITES = {"peg": "peg_tip", "hammer": "hammer_face"}

NUM_JOINTS = 7
JOINT_LIMIT_RAD = np.array([2.96706, 2.0944, 2.96706, 2.0944, 2.96706, 2.0944, 3.05433])
TORQUE_LIMIT_NM = np.array([320.0, 320.0, 176.0, 176.0, 110.0, 40.0, 40.0])
JOINT_DAMPING = 0.5
LINKS = tuple(f"link{i}" for i in range(1, NUM_JOINTS + 1))


def robot_xml(tool: str, scene: str | ET.Element | None = None) -> ET.Element:
    """MJCF of the arm with `tool` fixed at the flange, plus an optional task scene.

    `scene` is an asset name (`assets/<scene>_scene.xml`) or a parsed `<mujoco>` element;
    its sections are appended after the robot's, so the arm keeps qpos[0:7].
    """
    if tool not in TOOLS:
        raise InputError(f"unknown tool {tool!r}; valid tools: {', '.join(TOOLS)}")
    root = ET.parse(ASSETS / "iiwa14.xml").getroot()
    tool_body = ET.parse(ASSETS / f"{tool}_tool.xml").getroot().find("worldbody/body")
    flange = root.find(".//site[@name='flange']")
    tool_body.set("pos", flange.get("pos"))
    root.find(".//body[@name='link7']").append(tool_body)
    if scene is not None:
        if isinstance(scene, str):
            scene = ET.parse(ASSETS / f"{scene}_scene.xml").getroot()
        for section in scene:
            existing = root.find(section.tag)
            if existing is None:
                root.append(section)
            else:
                existing.extend(list(section))
    return root


def compile_model(root: ET.Element, *, gravity: bool, timestep_s: float) -> mujoco.MjModel:
    """Compile MJCF with the study's physics options (Euler, `timestep_s`, gravity flag)."""
    model = mujoco.MjModel.from_xml_string(ET.tostring(root, encoding="unicode"))
    model.opt.gravity[:] = (0.0, 0.0, -9.81) if gravity else (0.0, 0.0, 0.0)
    model.opt.timestep = timestep_s
    model.opt.integrator = mujoco.mjtIntegrator.mjINT_EULER
    for i in range(NUM_JOINTS):
        joint = model.joint(f"joint{i + 1}")
        if joint.qposadr[0] != i or joint.dofadr[0] != i:
            raise RuntimeError(f"joint{i + 1} must be qpos/qvel index {i}")
    return model


def robot_model(
    tool: str,
    *,
    gravity: bool,
    timestep_s: float = 0.01,
    mass_scale: float = 1.0,
    tool_mass_kg: float | None = None,
) -> mujoco.MjModel:
    """Arm + tool only (no scene, contacts disabled): the controllers' model.

    `mass_scale` multiplies every link's (and the tool's) mass and inertia, for
    model-mismatch experiments; 1.0 is the simulated robot. `tool_mass_kg` makes the
    tool a solid of that mass spread uniformly over its geoms (`uniform_tool`); None
    is the simulated tool (1 kg at the tool origin).
    """
    if not mass_scale > 0:
        raise InputError(f"mass_scale must be positive, got {mass_scale}")
    root = robot_xml(tool)
    if tool_mass_kg is not None:
        uniform_tool(root, tool_mass_kg)
    model = compile_model(root, gravity=gravity, timestep_s=timestep_s)
    model.opt.disableflags |= mujoco.mjtDisableBit.mjDSBL_CONTACT
    scaled = [model.body(name).id for name in (*LINKS, "tool")]
    model.body_mass[scaled] *= mass_scale
    model.body_inertia[scaled] *= mass_scale
    model.body_subtreemass[scaled] *= mass_scale
    return model


def uniform_tool(root: ET.Element, mass_kg: float) -> None:
    """Give the tool of robot MJCF `root` the inertia of its geoms at a uniform density
    with total mass `mass_kg` (kg): the centre of mass and principal axes MuJoCo infers
    for a body without `<inertial>`, the inertia scaled to the mass.

    The released pushing controllers' own model (full_pushing_experiment_no_collision.xml
    until 01849f9) had no `<inertial>` on its peg, so MuJoCo gave the peg its geoms'
    0.158 kg at 1000 kg/m^3, centre of mass 27.4 mm along the tool axis, against the
    simulated 1 kg at the tool origin.
    """
    if not mass_kg > 0:
        raise InputError(f"the tool's mass must be positive, got {mass_kg} kg")
    body = root.find(".//body[@name='tool']")
    body.remove(body.find("inertial"))
    geoms = mujoco.MjModel.from_xml_string(ET.tostring(root, encoding="unicode"))
    tool = geoms.body("tool").id
    scale = mass_kg / geoms.body_mass[tool]
    inertial = {
        "pos": geoms.body_ipos[tool],
        "quat": geoms.body_iquat[tool],
        "mass": [mass_kg],
        "diaginertia": scale * geoms.body_inertia[tool],
    }
    ET.SubElement(
        body, "inertial", {k: " ".join(repr(float(x)) for x in v) for k, v in inertial.items()}
    )


def scene_model(
    scene: str | ET.Element,
    tool: str,
    *,
    gravity: bool,
    timestep_s: float = 0.01,
) -> mujoco.MjModel:
    """Robot + tool + the task scene: the simulated world."""
    return compile_model(robot_xml(tool, scene), gravity=gravity, timestep_s=timestep_s)


def subtree_mass(model: mujoco.MjModel) -> np.ndarray:
    """Mass (kg) carried by each joint: link_i and everything distal to it, tool included."""
    return np.array([model.body_subtreemass[model.body(name).id] for name in LINKS])
