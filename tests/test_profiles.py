"""The paper and released profiles: what each resolves to, cell by cell, and
the physics of the released settings."""

import inspect
from pathlib import Path

import mujoco
import numpy as np
import pytest
import torch
from plant import FreeSpacePlant

from torchrl_actionspaces.envs import HammerEnv, PegInsertionEnv, PushingEnv
from torchrl_actionspaces.envs.peg_insertion import site_pose_ik
from torchrl_actionspaces.envs.pushing import INITIAL_Q, PEG_DOWN
from torchrl_actionspaces.recipes import RECIPES
from torchrl_actionspaces.registry import CONTROLLERS, TASKS
from torchrl_actionspaces.robot.arm import (
    JOINT_LIMIT_RAD,
    TORQUE_LIMIT_NM,
    robot_model,
    subtree_mass,
)
from torchrl_actionspaces.robot.rotations import mat_to_rotvec, rotvec_to_mat
from torchrl_actionspaces.training.config import load_config
from torchrl_actionspaces.training.make import make_env, make_training_env
from torchrl_actionspaces.training.profiles import (
    CORRECTIONS,
    DIFFERENCES,
    difference_values,
    profile_overrides,
)
from torchrl_actionspaces.transforms import InverseDynamicsController, JointPDController

ROOT = Path(__file__).resolve().parents[1]
CELLS = [(t, c, a) for t in TASKS for c in CONTROLLERS for a in ("ppo", "sac")]
Q_NOMINAL = np.array([0.0, 0.6, 0.0, -1.5, 0.0, 0.8, 0.0])
DT = 0.01


def resolved(task, controller, algorithm, *extra):
    overrides = [f"task={task}", f"controller={controller}", *extra]
    return load_config(RECIPES / f"{algorithm}.yaml", overrides, algorithm=algorithm)


def plain(task, controller, algorithm):
    """The recipe's config without any profile resolution: today's defaults."""
    overrides = [f"task={task}", f"controller={controller}"]
    return load_config(RECIPES / f"{algorithm}.yaml", overrides)


# --- what each profile resolves to ---------------------------------------------------
@pytest.mark.parametrize(("task", "controller", "algorithm"), CELLS)
def test_paper_profile_is_todays_defaults(task, controller, algorithm):
    """profile=paper adds nothing, and every row's paper value is the default: the yaml's
    for recipe keys, the env's or controller's keyword default for settings."""
    assert resolved(task, controller, algorithm) == plain(task, controller, algorithm)
    cfg = plain(task, controller, algorithm)
    env_defaults = {
        **_keyword_defaults(TASKS[task]),
        **_keyword_defaults(CONTROLLERS[controller]),
    }
    for name in DIFFERENCES:
        paper, _ = difference_values(name, task, controller, algorithm)
        for key, value in paper.items():
            section, _, leaf = key.rpartition(".")
            default = env_defaults[leaf] if section else cfg[leaf]
            assert _same(value, default), (name, key, value, default)


def _keyword_defaults(cls: type) -> dict:
    out = {}
    for klass in reversed(cls.__mro__):
        init = klass.__dict__.get("__init__")
        if init is not None and klass.__module__.startswith("torchrl_actionspaces"):
            for p in inspect.signature(init).parameters.values():
                if p.kind is inspect.Parameter.KEYWORD_ONLY:
                    out[p.name] = p.default
    return out


def _same(a, b) -> bool:
    if a is None or b is None:
        return a is b
    if isinstance(a, str) or isinstance(b, str):
        return a == b
    return np.allclose(np.asarray(a, dtype=float), np.asarray(b, dtype=float), rtol=0, atol=0)


# The released configuration per cell, written from the released code's configs
# (examples/param_files/ of gym-kuka-mujoco at a01877d; docs/reproduction.md) independently
# of profiles.py.
RELEASED_BUDGET = {
    ("peg_insertion", "inverse_dynamics", "ppo"): 10_000_000,
    ("peg_insertion", "impedance", "ppo"): 500_000,
    ("hammer", "inverse_dynamics", "sac"): 500_000,
    ("hammer", "impedance", "sac"): 500_000,
    ("pushing", "torque", "sac"): 1_000_000,
    ("pushing", "joint_pd", "sac"): 1_000_000,
    ("pushing", "inverse_dynamics", "sac"): 1_000_000,
    ("pushing", "impedance", "sac"): 1_000_000,
}
RELEASED_FRICTION = {  # robot, tool, scene-geom sliding friction
    "hammer": (0.6, 0.6, 0.6),
    "peg_insertion": (0.2, 0.3, 0.2),
    "pushing": (0.6, 0.3, None),
}


@pytest.mark.parametrize(("task", "controller", "algorithm"), CELLS)
def test_released_profile_resolves_to_the_released_configs(task, controller, algorithm):
    """Recipe keys, env and controller settings of profile=released against the released
    configs, and the env built from them: its episode, observation size, torque limits,
    friction and the controller's gains."""
    cfg = resolved(task, controller, algorithm, "profile=released")
    default = plain(task, controller, algorithm)
    assert cfg["lr"] == (1e-3 if algorithm == "ppo" else 3e-4)
    expected_budget = RELEASED_BUDGET.get((task, controller, algorithm), default["total_frames"])
    assert cfg["total_frames"] == expected_budget
    if algorithm == "sac":
        assert cfg["reward_scale"] == (10.0 if task == "pushing" else None)
    for key in ("gamma", "num_envs", "frames_per_batch", "batch_size", "buffer_size"):
        if key in default:
            assert cfg[key] == default[key]

    env = make_training_env({**cfg, "num_envs": 1}, algorithm)
    base, ctrl = env.base_env, env.transform[0]
    episode_substeps = {"hammer": 310, "peg_insertion": 200, "pushing": 200}[task]
    assert base.episode_substeps == episode_substeps
    observation_size = {"hammer": 16, "pushing": 6, "peg_insertion": 29}[task]
    if (task, controller) == ("peg_insertion", "impedance"):
        observation_size = 15
    assert env.observation_spec["observation"].shape[-1] == observation_size
    assert env.reset()["observation"].shape[-1] == observation_size
    np.testing.assert_array_equal(base.torque_limit_nm, 300.0)
    np.testing.assert_array_equal(base.model.actuator_ctrlrange[:7, 1], 300.0)
    np.testing.assert_array_equal(ctrl.torque_limit_nm, 300.0)
    robot, tool, scene = RELEASED_FRICTION[task]
    friction = _part_friction(base.model)
    assert friction["robot"] == {robot}
    assert friction["tool"] == {tool}
    if scene is not None:
        assert friction["scene"] == {scene}
    if controller in ("inverse_dynamics", "impedance"):
        assert ctrl.inverse_dynamics_form == "continuous"
    if controller == "joint_pd":
        np.testing.assert_allclose(ctrl.kd, 0.0027, rtol=1e-12)
    if task == "hammer":
        assert base.nail_observation_scale == 10.0
        nail = base.model.joint("nail")
        np.testing.assert_allclose(base.model.jnt_solimp[nail.id, :3], [0.9, 0.95, 0.001])
        np.testing.assert_allclose(base.model.dof_solimp[nail.dofadr[0], :3], [1.0, 0.9, 0.001])
    if task == "peg_insertion":
        assert base.hole_clearance_m == pytest.approx(0.00714)
        assert base.observation_frame == "peg_tip"
        assert base.hole_rotation == "random_axis"
    if task == "pushing":
        assert base.orientation_penalty == "rotation"
        block = base.model.geom("block").id
        np.testing.assert_allclose(base.model.geom_solimp[block, :3], [1.0, 0.9, 0.001])


def _part_friction(model: mujoco.MjModel) -> dict[str, set[float]]:
    robot = {model.body(f"link{i}").id for i in range(8)}
    tool = model.body("tool").id
    out = {"robot": set(), "tool": set(), "scene": set()}
    for geom in range(model.ngeom):
        body = int(model.geom_bodyid[geom])
        part = "robot" if body in robot else "tool" if body == tool else "scene"
        out[part].add(round(float(model.geom_friction[geom, 0]), 9))
    return out


def test_paper_profile_builds_todays_env():
    """The paper profile's env: 30-step hammering, 28 numbers, the iiwa's torque limits,
    MuJoCo's friction 1.0 on the tool, discrete inverse dynamics."""
    env = make_training_env({**resolved("hammer", "inverse_dynamics", "ppo"), "num_envs": 1}, "ppo")
    base, ctrl = env.base_env, env.transform[0]
    assert base.episode_substeps == 300 and base.observation_size == 28
    np.testing.assert_array_equal(base.torque_limit_nm, TORQUE_LIMIT_NM)
    assert _part_friction(base.model)["tool"] == {1.0}
    assert ctrl.inverse_dynamics_form == "discrete"


def test_order_is_yaml_then_profile_then_explicit_overrides():
    cfg = resolved("hammer", "joint_pd", "ppo", "profile=released", "lr=0.0005")
    assert cfg["lr"] == 0.0005
    assert cfg["controller_settings"]["kd_from"] == "unscaled"
    cfg = resolved(
        "hammer", "joint_pd", "ppo", "profile=released", "controller_settings.kd_from=scaled"
    )
    assert cfg["controller_settings"]["kd_from"] == "scaled"


def test_single_rows_switch_against_either_profile():
    """released=ppo_lr on paper changes only lr; paper=X on released undoes only X."""
    paper = plain("hammer", "joint_pd", "ppo")
    one = resolved("hammer", "joint_pd", "ppo", "released=ppo_lr")
    assert one["lr"] == 1e-3
    assert {k: v for k, v in one.items() if k not in ("lr", "released")} == {
        k: v for k, v in paper.items() if k not in ("lr", "released")
    }
    two = resolved("hammer", "joint_pd", "ppo", "released=ppo_lr, hammer_episode")
    assert two["env_settings"] == {"episode_substeps": 310}
    all_but = resolved("hammer", "joint_pd", "ppo", "profile=released", "paper=hammer_observation")
    assert all_but["env_settings"]["observation"] == "full"
    assert all_but["env_settings"]["episode_substeps"] == 310


def test_every_row_switches_something_in_some_cell():
    """No row is empty everywhere, and its paper and released values differ."""
    for name in DIFFERENCES:
        changed = False
        for cell in CELLS:
            paper, released = difference_values(name, *cell)
            assert paper.keys() == released.keys(), name
            changed |= any(not _same(paper[k], released[k]) for k in paper)
        assert changed, name


def test_bad_profile_or_row_names_raise():
    with pytest.raises(ValueError, match="valid profiles: paper, released"):
        resolved("hammer", "torque", "ppo", "profile=sb2")
    with pytest.raises(ValueError, match="valid differences: ppo_lr"):
        resolved("hammer", "torque", "ppo", "released=learning_rate")
    with pytest.raises(ValueError, match="in both"):
        resolved("hammer", "torque", "ppo", "released=ppo_lr", "paper=ppo_lr")
    with pytest.raises(ValueError, match="valid profiles"):
        profile_overrides("papers", "hammer", "torque", "ppo")


def test_readme_table_names_every_row():
    """The paper-vs-released table (docs/reproduction.md) has one row per difference,
    by name."""
    page = (ROOT / "docs" / "reproduction.md").read_text()
    for name in DIFFERENCES:
        assert f"| `{name}` |" in page, name


def test_run_config_records_the_resolved_values(tmp_path):
    """A recipe run with profile=released writes the resolved settings to config.yaml."""
    import yaml

    from torchrl_actionspaces.recipes import ppo

    ppo.main(
        [
            "task=hammer",
            "controller=joint_pd",
            "profile=released",
            "total_frames=256",
            "num_envs=4",
            "frames_per_batch=256",
            "progress=false",
            "logger.backend=none",
            f"output_dir={tmp_path}",
        ]
    )
    saved = yaml.safe_load((tmp_path / "seed0" / "config.yaml").read_text())
    assert saved["profile"] == "released" and saved["lr"] == 1e-3
    assert saved["env_settings"]["episode_substeps"] == 310
    assert saved["env_settings"]["observation"] == "state"
    assert saved["controller_settings"]["kd_from"] == "unscaled"


def test_sweep_passes_the_profile_to_every_run(tmp_path):
    from torchrl_actionspaces.study.plan import plan

    specs = plan(tmp_path, ["hammer"], ["joint_pd"], ["ppo", "sac"], [0], {}, ["profile=released"])
    assert all("profile=released" in spec.command(resume=None) for spec in specs)
    with pytest.raises(ValueError, match="valid profiles"):
        plan(tmp_path, ["hammer"], ["joint_pd"], ["ppo"], [0], {}, ["profile=sb2"])


# --- physics of the released settings ---------------------------------------------------
def test_released_inverse_dynamics_is_the_continuous_time_law():
    """inverse_dynamics_form="continuous" is mj_inverse without the discrete-time flag
    (H qdd + C + G + D qdot, the released controller) to 1e-9 N m; under MuJoCo's Euler
    step, whose joint damping 0.5 is implicit, joint 7 then gets 27% (+-3%) of the
    commanded acceleration, against 100% (to 1e-8) with the discrete form."""
    rng = np.random.default_rng(0)
    q, qdot = Q_NOMINAL + rng.uniform(-0.3, 0.3, 7), rng.uniform(-0.5, 0.5, 7)
    qdd = np.zeros((1, 7))
    qdd[0, 6] = 1.0
    fractions = {}
    for form in ("continuous", "discrete"):
        ctrl = InverseDynamicsController(inverse_dynamics_form=form)
        ctrl.bind("hammer", gravity=False, num_envs=1)
        plant = FreeSpacePlant("hammer", False, q, qdot)
        torque = ctrl.inverse_dynamics(ctrl.robot_state(plant.q, plant.qdot), qdd)
        if form == "continuous":
            data = mujoco.MjData(ctrl.model)
            data.qpos[:], data.qvel[:], data.qacc[:] = q, qdot, qdd[0]
            mujoco.mj_inverse(ctrl.model, data)
            np.testing.assert_allclose(torque[0], data.qfrc_inverse, rtol=0, atol=1e-9)
        before = plant.qdot[0]
        plant.step(torque)
        fractions[form] = ((plant.qdot[0] - before) / DT)[6]
    assert fractions["continuous"] == pytest.approx(0.27, abs=0.03)
    assert fractions["discrete"] == pytest.approx(1.0, abs=1e-8)


def test_released_joint_pd_damping_is_unscaled():
    """kd_from="unscaled": Kd = 0.0027 N m s/rad on every joint (kp 0.27, dt 0.01), so a
    joint moving at 1 rad/s at its setpoint gets -0.0027 N m; the paper's Kd is 0.0027 m_s
    (0.072 N m s/rad at joint 1). Kp is 0.27 m_s in both."""
    m_s = _bound_pd("scaled").subtree_mass
    for kd_from, expected in (("unscaled", np.full(7, 0.0027)), ("scaled", 0.0027 * m_s)):
        ctrl = _bound_pd(kd_from)
        np.testing.assert_allclose(ctrl.kp, 0.27 * m_s, rtol=1e-12)
        np.testing.assert_allclose(ctrl.kd, expected, rtol=1e-12)
        q, qdot = Q_NOMINAL[None], np.ones((1, 7))
        setpoint = (q.copy(), np.zeros((1, 7)))
        np.testing.assert_allclose(ctrl.torque(setpoint, q, qdot)[0], -expected, rtol=1e-12)
    assert m_s[0] == pytest.approx(26.61, abs=0.01)


def _bound_pd(kd_from: str) -> JointPDController:
    ctrl = JointPDController(kd_from=kd_from, gravity_compensation=False)
    ctrl.bind("hammer", gravity=False, num_envs=1)
    return ctrl


def test_released_hammer_episode_is_31_policy_steps():
    """episode_substeps=310: done (truncated) after 31 policy steps, not before."""
    env = make_env(
        "hammer", "torque", env_settings={"episode_substeps": 310}, num_envs=2, seed=0
    )
    rollout = env.rollout(40, policy=lambda td: td.set("action", torch.zeros(2, 7)))
    assert rollout.shape[-1] == 31
    done = rollout["next", "done"][..., 0]
    assert not done[:, :30].any() and done[:, 30].all()
    assert rollout["next", "truncated"][:, 30].all()


def test_released_hammer_observation_is_joints_and_nail_scaled_by_10():
    """observation="state", nail_observation_scale=10: 16 numbers, 10 [q, h, qdot, hdot]."""
    env = HammerEnv(seed=0, observation="state", nail_observation_scale=10.0)
    env.reset()
    env.qpos[0, env._nail_qpos] = -0.03
    env.qvel[0, env._nail_dof] = -0.2
    env.forward()
    obs = env._output(with_reward=False)["observation"][0].double().numpy()
    assert obs.shape == (16,)
    np.testing.assert_allclose(obs[:7], 10 * env.qpos[0, :7], rtol=1e-6)
    assert obs[7] == pytest.approx(-0.3, rel=1e-6)
    np.testing.assert_allclose(obs[8:15], 10 * env.qvel[0, :7], atol=1e-6)
    assert obs[15] == pytest.approx(-2.0, rel=1e-6)


def push_nail(env: HammerEnv, force_n: float, seconds: float) -> float:
    """Press the nail down with `force_n` for `seconds`, arm idle; return depth (m)."""
    env.reset()
    env.batch.bind("qfrc_applied")[:, env._nail_dof] = -force_n
    for _ in range(round(seconds / 0.01)):
        env.substep(np.zeros((env.num_envs, 7)))
    return float(-env.nail_height()[0])


def test_released_nail_limit_is_soft_and_its_friction_holds():
    """MuJoCo's default limit impedance (released) lets 100 N push the nail 12-13 cm deep
    (measured 12.4), past its 10 cm travel; the stiff default holds it to 10 cm (+-0.5 mm). The
    released friction impedance (1, .9, 0.001) holds below 20 N like the stiff one:
    19 N for 1 s moves the nail less than 1 mm."""
    released = HammerEnv(seed=0, nail_limit_solimp=(0.9, 0.95, 0.001))
    assert 0.12 < push_nail(released, 100.0, 1.0) < 0.13
    assert push_nail(HammerEnv(seed=0), 100.0, 1.0) == pytest.approx(0.10, abs=5e-4)
    friction = HammerEnv(seed=0, nail_friction_solimp=(1.0, 0.9, 0.001))
    assert push_nail(friction, 19.0, 1.0) < 1e-3
    assert push_nail(friction, 40.0, 0.1) > 0.01


def test_released_torque_limit_is_300_on_every_joint():
    """torque_limit_nm=300: 100 N m on joint 6 is applied unclipped (the iiwa's limit is
    40), and 400 N m is clipped to 300, by the env and the controller alike."""
    env = make_env("hammer", "torque", env_settings={"torque_limit_nm": 300.0}, seed=0)
    base, ctrl = env.base_env, env.transform
    env.reset()
    torque = np.zeros((1, 7))
    torque[0, 5] = 100.0
    base.substep(torque)
    assert base.data(0).actuator_force[5] == pytest.approx(100.0)
    torque[0, 5] = 400.0
    base.substep(torque)
    assert base.data(0).actuator_force[5] == pytest.approx(300.0)
    ctrl._base_env()
    np.testing.assert_array_equal(ctrl._clipped(np.full((1, 7), 1e3)), 300.0)


def test_released_peg_observation_is_in_the_peg_tip_frame_without_joints():
    """observation_frame="peg_tip", observe_joints=False: 15 numbers, R_tip^T of the world
    observation's position differences and velocities; the orientation error as in the
    world observation. Same seed, same hole; a hand-set moving state."""
    world = PegInsertionEnv(seed=3)
    tip_frame = PegInsertionEnv(seed=3, observation_frame="peg_tip", observe_joints=False)
    rng = np.random.default_rng(0)
    q, qdot = None, rng.uniform(-0.3, 0.3, 7)
    obs = {}
    for name, env in (("world", world), ("tip", tip_frame)):
        env.reset()
        q = env.aligned_q[0] + [0.05, 0.0, -0.04, 0.0, 0.03, 0.06, 0.2] if q is None else q
        env.qpos[0, :7], env.qvel[0, :7] = q, qdot
        env.forward()
        obs[name] = env._output(with_reward=False)["observation"][0].double().numpy()
    np.testing.assert_array_equal(world.hole_pos, tip_frame.hole_pos)
    assert obs["tip"].shape == (15,)
    R = world.site_mat(world._tip)[0]
    w = obs["world"]
    np.testing.assert_allclose(obs["tip"][0:3], R.T @ w[14:17], atol=1e-6)
    np.testing.assert_allclose(obs["tip"][3:6], w[17:20], atol=1e-6)
    np.testing.assert_allclose(obs["tip"][6:9], R.T @ w[20:23], atol=1e-6)
    np.testing.assert_allclose(obs["tip"][9:12], R.T @ w[23:26], atol=1e-6)
    np.testing.assert_allclose(obs["tip"][12:15], R.T @ w[26:29], atol=1e-6)
    assert np.linalg.norm(w[20:26]) > 0.1  # the velocities are not zero


def test_released_hole_distribution_rotates_about_random_3d_axes():
    """hole_rotation="random_axis": rotation angles up to 45 deg about axes with a vertical
    part (the horizontal-axis default has none); the hole axis then tilts less, on
    average, than under the default's uniform 0-45 deg tilt (its mean 22.5 deg): for
    cos(tilt) = cos a + n_z^2 (1 - cos a), E[tilt] is about 18 deg."""
    tilts, verticals, angles = {}, {}, {}
    for rotation in ("horizontal_axis", "random_axis"):
        env = PegInsertionEnv(seed=0, hole_rotation=rotation)
        mats = np.stack([env.sample_hole_pose()[1] for _ in range(4000)])
        rotvec = mat_to_rotvec(mats)
        angles[rotation] = np.degrees(np.linalg.norm(rotvec, axis=1))
        verticals[rotation] = np.abs(rotvec[:, 2]) / np.linalg.norm(rotvec, axis=1)
        tilts[rotation] = np.degrees(np.arccos(np.clip(mats[:, 2, 2], -1, 1)))
    assert angles["random_axis"].max() <= 45.0 + 1e-9 and angles["random_axis"].max() > 44.0
    assert verticals["horizontal_axis"].max() < 1e-9
    assert (verticals["random_axis"] > 0.5).mean() > 0.3
    assert tilts["horizontal_axis"].mean() == pytest.approx(22.5, abs=1.0)
    assert tilts["random_axis"].mean() == pytest.approx(18.0, abs=1.5)
    env = PegInsertionEnv(num_envs=4, seed=0, hole_rotation="random_axis")
    env.reset()  # the reachability filter and the IK start work with these poses
    assert np.abs(env.hole_pos - [0.85, 0.0, 1.3]).max() <= 0.1


def test_released_pushing_observation_is_the_tip_velocity_times_10():
    env = PushingEnv(seed=0, observation="tip_velocity")
    env.reset()
    env.qvel[0, :7] = np.linspace(-0.3, 0.3, 7)
    env.forward()
    obs = env._output(with_reward=False)["observation"][0].double().numpy()
    assert obs.shape == (6,)
    np.testing.assert_allclose(obs, 10 * env.site_velocity(env._tip)[0], rtol=1e-6)
    assert np.linalg.norm(obs) > 1.0


def test_released_pushing_orientation_term_counts_the_turn_about_the_peg_axis():
    """orientation_penalty="rotation": the peg straight down but turned 0.5 rad about its
    axis costs 0.01 x 0.5^2 per second; the tilt term sees no error there. Both from the
    reward of one substep with every other weight set to 0."""
    rewards = {}
    for penalty in ("tilt", "rotation"):
        env = PushingEnv(seed=0, orientation_penalty=penalty, reward_weights=(0, 0, 0, 0.01))
        env.reset()
        model = robot_model("peg", gravity=False)
        data = mujoco.MjData(model)
        target = PEG_DOWN @ rotvec_to_mat(np.array([0.0, 0.0, 0.5]))
        q = site_pose_ik(model, data, model.site("peg_tip").id, [0.6, 0.0, 1.3], target, INITIAL_Q)
        assert q is not None
        env.qpos[0, :7] = q
        env.forward()
        rewards[penalty] = env._substep_reward()[0]
    assert rewards["tilt"] == pytest.approx(0.0, abs=1e-12)
    assert rewards["rotation"] == pytest.approx(-0.01 * 0.5**2, rel=1e-6)


def test_profile_markdown_lists_each_cells_settings():
    """The printed list is profile_overrides per cell: released joint PD on hammering sets
    the unscaled Kd and the 31-step episode; the paper profile sets nothing anywhere."""
    from torchrl_actionspaces.training.profiles import profile_markdown

    text = profile_markdown("released", ["ppo"], ["hammer"], ["joint_pd", "torque"])
    joint_pd, torque = text.splitlines()[2:]
    assert joint_pd.startswith("- ppo/hammer/joint_pd: `lr=0.001`")
    assert "`controller_settings.kd_from=unscaled`" in joint_pd
    assert "`env_settings.episode_substeps=310`" in joint_pd
    assert "kd_from" not in torque
    paper = profile_markdown("paper", ["ppo", "sac"], ["pushing"], ["impedance"])
    assert paper.splitlines()[2:] == [
        "- ppo/pushing/impedance: nothing",
        "- sac/pushing/impedance: nothing",
    ]


def _get(cfg: dict, key: str):
    for part in key.split("."):
        cfg = cfg[part]
    return cfg


@pytest.mark.parametrize("task, controller, algorithm", CELLS)
def test_reproduction_is_released_plus_its_corrections(task, controller, algorithm):
    """profile=reproduction resolves, cell by cell, to profile=released with the rows of
    CORRECTIONS that apply to the cell on top: every corrected key has the correction's
    value, every other key the released profile's."""
    released = resolved(task, controller, algorithm, "profile=released")
    reproduction = resolved(task, controller, algorithm, "profile=reproduction")
    corrected = {}
    for correction in CORRECTIONS.values():
        corrected.update(correction.values(task, controller, algorithm) or {})
    assert corrected["also_windows"] == [500]
    assert ("env_settings.observation" in corrected) == (task == "pushing")
    for key, value in corrected.items():
        assert _get(reproduction, key) == value, key
    for key in profile_overrides("released", task, controller, algorithm):
        if key not in corrected:
            assert _get(reproduction, key) == _get(released, key), key


def test_reproduction_sac_peg_bounds_give_the_authors_torques_and_setpoints():
    """SAC peg insertion, profile=reproduction (gravity off): one step of the full-scale
    torque action applies 4.5 N m at joint 1 (the authors' SAC peg file: Box 300 / 10 x
    0.015 at 10 N m per unit) and m_s / m_s1 of it at the others; the inverse-dynamics
    bound is 0.09 of each joint's half range (scale 1 rad, so the setpoint's reach)."""
    cfg = resolved("peg_insertion", "torque", "sac", "profile=reproduction")
    env = make_training_env(cfg, "sac")
    td = env.reset()
    td["action"] = env.action_spec.space.high.expand(1, 7).clone()
    env.step(td)
    applied = env.base_env._ctrl[0, :7]
    m_s = subtree_mass(robot_model("peg", gravity=False))
    np.testing.assert_allclose(applied, 4.5 * m_s / m_s[0], rtol=1e-4)
    cfg = resolved("peg_insertion", "inverse_dynamics", "sac", "profile=reproduction")
    high = make_training_env(cfg, "sac").action_spec.space.high.numpy()
    np.testing.assert_allclose(high[0], 0.09 * JOINT_LIMIT_RAD, rtol=1e-4)  # 5 decimals
