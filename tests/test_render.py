"""Offscreen rendering of each task's scene (headless: EGL or OSMesa)."""

import os
import subprocess
import sys

import mujoco
import numpy as np
import pytest

from torchrl_actionspaces import TASKS, make_env
from torchrl_actionspaces.envs.render import gl_backend
from torchrl_actionspaces.robot.arm import LINKS

# geoms of the task objects the camera must show, by body name
TASK_BODIES = {"peg_insertion": ("hole",), "hammer": ("nail", "nail_block"), "pushing": ("block",)}
HEIGHT, WIDTH = 120, 160


def segmentation(env, index: int) -> np.ndarray:
    """Body id seen at each pixel (-1: background, skybox or a site) from the task camera."""
    gl_backend()
    renderer = mujoco.Renderer(env.model, HEIGHT, WIDTH)
    renderer.enable_segmentation_rendering()
    renderer.update_scene(env.data(index), camera=env.scene)
    ids, types = np.moveaxis(renderer.render(), -1, 0)
    renderer.close()
    geom = (types == int(mujoco.mjtObj.mjOBJ_GEOM)) & (ids >= 0)
    return np.where(geom, env.model.geom_bodyid[np.where(geom, ids, 0)], -1)


def body_ids(env, names) -> list[int]:
    return [env.model.body(name).id for name in names]


@pytest.mark.parametrize("task", list(TASKS))
def test_render_shows_the_scene_and_the_arm_moving(task):
    """The task camera shows the arm (with its tool) and the task's objects; a frame is a
    pure function of the state; turning joint 1 by 0.3 rad changes the arm's pixels."""
    env = make_env(task, "torque", seed=0)
    env.reset()
    base = env.base_env
    frame = base.render(0, width=WIDTH, height=HEIGHT)
    assert frame.shape == (HEIGHT, WIDTH, 3) and frame.dtype == np.uint8
    assert frame.std() > 10  # not blank: a uniform image has std 0
    assert len(np.unique(frame.reshape(-1, 3), axis=0)) > 100
    np.testing.assert_array_equal(base.render(0, width=WIDTH, height=HEIGHT), frame)

    seen = segmentation(base, 0)
    arm = np.isin(seen, body_ids(base, (*LINKS, "tool")))
    assert arm.mean() > 0.02  # the arm covers more than 2% of the picture
    for body in TASK_BODIES[task]:
        assert (seen == base.model.body(body).id).sum() > 20, f"{body} not in view"

    base.qpos[0, 0] += 0.3
    base.forward()
    moved = base.render(0, width=WIDTH, height=HEIGHT)
    arm_after = np.isin(segmentation(base, 0), body_ids(base, (*LINKS, "tool")))
    changed = np.abs(moved.astype(int) - frame.astype(int)).max(-1) > 30
    swept = arm ^ arm_after  # pixels the arm left or entered
    assert swept.mean() > 0.005
    assert changed[swept].mean() > 0.5  # most of them show a different colour
    env.close()


def test_render_rejects_bad_arguments():
    env = make_env("hammer", "torque")
    env.reset()
    with pytest.raises(ValueError, match="valid cameras: hammer"):
        env.render(0, camera="top")
    with pytest.raises(ValueError, match="index must be in"):
        env.render(1)
    with pytest.raises(ValueError, match="width must be a positive integer"):
        env.render(0, width=0)


def test_a_world_is_rendered_only_once_it_has_been_reset():
    """Before reset a world is MuJoCo's unset state, which draws a black frame: render
    refuses it, naming reset; a partial reset makes only the worlds it reset drawable,
    and a world put in a saved state (a resumed run's) is drawable too."""
    env = make_env("hammer", "torque", num_envs=2, seed=0)
    with pytest.raises(ValueError, match=r"world 0 has not been reset: call env.reset\(\)"):
        env.render(0, width=WIDTH, height=HEIGHT)
    base = env.base_env
    base.reset_worlds([1])
    assert base.render(1, width=WIDTH, height=HEIGHT).std() > 10
    with pytest.raises(ValueError, match="world 0 has not been reset"):
        base.render(0)
    saved = base.world_state([1])
    other = make_env("hammer", "torque", num_envs=2, seed=0).base_env
    other.set_world_state([0], saved)
    np.testing.assert_array_equal(
        other.render(0, width=WIDTH, height=HEIGHT), base.render(1, width=WIDTH, height=HEIGHT)
    )
    env.close()
    other.close()


def test_training_works_without_gl_and_rendering_names_the_library():
    """With a GL backend that cannot load (OSMesa under a PyOpenGL bound to EGL), the
    package imports and an env steps; render alone fails, naming libosmesa6."""
    code = (
        "from torchrl_actionspaces import make_env\n"
        "from torchrl_actionspaces.envs.render import RenderingUnavailableError\n"
        "env = make_env('hammer', 'torque')\n"
        "assert env.rollout(3, break_when_any_done=False).shape[-1] == 3\n"
        "try:\n"
        "    env.render(0)\n"
        "except RenderingUnavailableError as error:\n"
        "    print(error)\n"
    )
    environment = {**os.environ, "MUJOCO_GL": "osmesa", "PYOPENGL_PLATFORM": "egl"}
    result = subprocess.run(
        [sys.executable, "-c", code], env=environment, capture_output=True, text=True
    )
    assert result.returncode == 0, result.stderr
    assert "MUJOCO_GL=osmesa" in result.stdout and "libosmesa6" in result.stdout
