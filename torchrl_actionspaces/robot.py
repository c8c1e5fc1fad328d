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
) -> mujoco.MjModel:
    """Arm + tool only (no scene, contacts disabled): the controllers' model.

    `mass_scale` multiplies every link's (and the tool's) mass and inertia, for
    model-mismatch experiments; 1.0 is the simulated robot.
    """
    if not mass_scale > 0:
        raise InputError(f"mass_scale must be positive, got {mass_scale}")
    model = compile_model(robot_xml(tool), gravity=gravity, timestep_s=timestep_s)
    model.opt.disableflags |= mujoco.mjtDisableBit.mjDSBL_CONTACT
    scaled = [model.body(name).id for name in (*LINKS, "tool")]
    model.body_mass[scaled] *= mass_scale
    model.body_inertia[scaled] *= mass_scale
    model.body_subtreemass[scaled] *= mass_scale
    return model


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
