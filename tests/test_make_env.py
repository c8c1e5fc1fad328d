"""make_env composes every task with every controller."""

import numpy as np
import pytest
import torch
from tensordict import TensorDict
from torchrl.envs import Compose, RewardSum, TransformedEnv
from torchrl.envs.utils import check_env_specs

from torchrl_actionspaces import CONTROLLERS, TASKS, make_env
from torchrl_actionspaces.errors import InputError
from torchrl_actionspaces.registry import controller_defaults
from torchrl_actionspaces.transforms import ControllerTransform

COMBOS = [(t, c) for t in TASKS for c in CONTROLLERS]


@pytest.mark.parametrize("num_envs", [1, 16])
@pytest.mark.parametrize(("task", "controller"), COMBOS)
def test_every_combination_passes_check_env_specs(task, controller, num_envs):
    env = make_env(task, controller, num_envs=num_envs, seed=0)
    check_env_specs(env)
    assert isinstance(env.transform, ControllerTransform)
    spec = env.action_spec
    np.testing.assert_allclose(spec.space.high[0].numpy(), env.transform.bound, rtol=1e-6)
    np.testing.assert_allclose(spec.space.low[0].numpy(), -env.transform.bound, rtol=1e-6)


@pytest.mark.parametrize("controller", list(CONTROLLERS))
def test_policy_step_is_ten_substeps_and_episode_is_thirty_steps(controller):
    """One policy step advances the base env by exactly 10 substeps; hammering ends
    (truncated) at policy step 30 = 300 substeps, for every env."""
    env = make_env("hammer", controller, num_envs=4, seed=0)
    env.reset()
    base = env.base_env
    zero = TensorDict({"action": torch.zeros(env.action_spec.shape)}, batch_size=[4])
    for k in range(1, 31):
        out = env.step(zero.clone())["next"]
        assert (base._substep_count == 10 * k).all()
        assert bool(out["done"].all()) == (k == 30)
    assert out["truncated"].all() and not out["terminated"].any()


def test_finished_envs_are_not_stepped_past_their_end():
    """After the last policy step, stepping again leaves a finished env where it was."""
    env = make_env("hammer", "impedance", num_envs=2, seed=0)
    env.reset()
    action = TensorDict({"action": torch.full((2, 6), 0.3)}, batch_size=[2])
    for _ in range(30):
        env.step(action.clone())
    q = env.base_env.qpos.copy()
    env.step(action.clone())
    np.testing.assert_array_equal(env.base_env.qpos, q)
    assert (env.base_env._substep_count == 300).all()


def test_bad_names_and_actions_raise_clear_errors():
    with pytest.raises(ValueError, match="valid tasks: .*hammer"):
        make_env("juggling", "impedance")
    with pytest.raises(ValueError, match="valid controllers: .*joint_pd"):
        make_env("hammer", "hybrid")
    with pytest.raises(ValueError, match="unknown impedance controller .*valid: .*mass_scale"):
        make_env("hammer", "impedance", controller_settings={"stiffnes": 3.0})
    with pytest.raises(ValueError, match="unknown hammer env setting.*'bound'"):
        make_env("hammer", "impedance", env_settings={"bound": 1.0})
    renamed = "^inverse_dynamics controller setting 'kd' is now 'damping'$"
    with pytest.raises(InputError, match=renamed):
        make_env("hammer", "inverse_dynamics", controller_settings={"kd": 2.0})
    env = make_env("hammer", "joint_pd", num_envs=3, seed=0)
    env.reset()
    action = torch.zeros(3, 7)
    action[1, 4] = float("nan")
    with pytest.raises(ValueError, match=r"env index\(es\) \[1\]"):
        env.step(TensorDict({"action": action}, batch_size=[3]))


def test_settings_reach_env_and_controller():
    env = make_env(
        "hammer",
        "inverse_dynamics",
        env_settings={"physics_steps_per_substep": 5},
        controller_settings={"stiffness": 1.0, "scale_rad": 1.0, "bound": 3.0, "mass_scale": 1.1},
    )
    env.reset()
    assert env.base_env.model.opt.timestep == pytest.approx(0.002)
    ctrl = env.transform
    assert ctrl.stiffness == 1.0 and ctrl.damping_gain == pytest.approx(2.0)
    assert ctrl.mass_scale == 1.1
    assert ctrl.timestep_s == pytest.approx(0.002)
    np.testing.assert_allclose(env.action_spec.space.high[0].numpy(), 3.0)


@pytest.mark.parametrize("controller", list(CONTROLLERS))
def test_model_tool_mass_reaches_every_controller(controller):
    """`model_tool_mass_kg` is a setting of every controller: its own model's tool then
    weighs that, so it computes its quantities from that model, not the simulation's;
    the default None is the simulated tool. A mass that is not positive is refused."""
    ctrl = make_env(
        "pushing", controller, controller_settings={"model_tool_mass_kg": 0.1582}
    ).transform
    assert ctrl.model.body_mass[ctrl.model.body("tool").id] == 0.1582
    assert ctrl._simulation is None
    default = make_env("pushing", controller).transform
    assert default.model_tool_mass_kg is None and default._simulation is not None
    assert default.model.body_mass[default.model.body("tool").id] == 1.0
    with pytest.raises(InputError, match="model_tool_mass_kg must be positive"):
        make_env("pushing", controller, controller_settings={"model_tool_mass_kg": 0.0})


@pytest.mark.parametrize(
    ("task", "expected"),
    [
        ("peg_insertion", (0.3, 0.1, "tool")),
        ("hammer", (0.9, 0.3, "world")),
        ("pushing", (0.9, 0.3, "world")),
    ],
)
def test_impedance_scales_and_frame_follow_the_task(task, expected):
    """s_p = 0.3 m, s_r = 0.1 rad in the peg-tip frame for peg insertion;
    0.9 m, 0.3 rad in the world frame for hammering and pushing; explicit settings win."""
    ctrl = make_env(task, "impedance").transform
    assert (ctrl.position_scale_m, ctrl.rotation_scale_rad, ctrl.position_frame) == expected
    ctrl = make_env(
        task,
        "impedance",
        controller_settings={"position_scale_m": 0.5, "position_frame": "world"},
    ).transform
    assert (ctrl.position_scale_m, ctrl.position_frame) == (0.5, "world")


@pytest.mark.parametrize("task", list(TASKS))
def test_policy_step_reward_is_the_sum_of_its_substep_rewards_times_dt(task):
    """The reward of a policy step through make_env is sum_k r(s_k) x 0.01 s over its 10
    substeps, r the task's reward at the state after substep k (recorded here around the
    base env's `advance`, which every substep ends with). A world that diverges in
    substep 5 gets the rewards of substeps 1-4 only: the unstable substep contributes 0
    and its episode is over."""
    env = make_env(task, "joint_pd", num_envs=2, seed=0)
    base = env.base_env
    advance = base.advance  # every substep's physics and reward, fused or not
    recorded, blow_up_before = [], {}

    def recording_advance(any_finished):
        if len(recorded) in blow_up_before:
            base.qvel[blow_up_before[len(recorded)], :7] = 1e15
        advance(any_finished)
        recorded.append(base._substep_reward().copy())

    base.advance = recording_advance
    td = env.reset()
    if task == "hammer":  # the reward, -h - hdot of the nail, moves once the nail does
        base.qpos[:, base._nail_qpos] = -0.03
        base.qvel[:, base._nail_dof] = -0.2
        base.batch.bind("qfrc_applied")[:, base._nail_dof] = -50.0
    action = torch.tensor([[0.3] * 7, [-0.2] * 7])
    td = env.step(td.set("action", action))
    assert len(recorded) == 10
    assert np.ptp(np.array(recorded), axis=0).min() > 0  # the substeps' rewards differ
    expected = 0.01 * np.sum(recorded, axis=0)
    np.testing.assert_allclose(td["next", "reward"][:, 0].numpy(), expected, rtol=1e-6)

    recorded.clear()
    blow_up_before[4] = 1  # world 1 diverges in the 5th substep
    td = env.step(td["next"].clone().set("action", action))
    assert len(recorded) == 10
    assert td["next", "unstable"][:, 0].tolist() == [False, True]
    steps = np.array(recorded)
    expected = 0.01 * np.array([steps[:, 0].sum(), steps[:4, 1].sum()])
    np.testing.assert_allclose(td["next", "reward"][:, 0].numpy(), expected, rtol=1e-6)


@pytest.mark.parametrize("aggregation", ["sum", "mean", "last"])
def test_reward_aggregation_takes_torchrl_multiaction_names(aggregation):
    """reward_aggregation (TorchRL MultiAction's names) combines a policy step's substep
    rewards r dt: "sum" (the default), "mean" over the substeps the world ran, "last"
    the last one's. A world that diverges in substep 5 ran 5 substeps, the 5th worth 0."""
    env = make_env(
        "pushing",
        "joint_pd",
        num_envs=2,
        seed=0,
        env_settings={"reward_aggregation": aggregation},
    )
    base = env.base_env
    advance, recorded = base.advance, []

    def recording_advance(any_finished):
        if len(recorded) == 4:
            base.qvel[1, :7] = 1e15
        advance(any_finished)
        recorded.append(0.01 * base._substep_reward())

    base.advance = recording_advance
    td = env.step(env.reset().set("action", torch.tensor([[0.3] * 7, [-0.2] * 7])))
    assert td["next", "unstable"][:, 0].tolist() == [False, True]
    steps = np.array(recorded)
    assert np.ptp(steps[:, 0]) > 0 and (steps[:4, 1] != 0).all()  # the rewards differ
    expected = {
        "sum": [steps[:, 0].sum(), steps[:4, 1].sum()],
        "mean": [steps[:, 0].mean(), steps[:4, 1].sum() / 5],
        "last": [steps[-1, 0], 0.0],
    }[aggregation]
    np.testing.assert_allclose(td["next", "reward"][:, 0].numpy(), expected, rtol=1e-6)
    with pytest.raises(ValueError, match="valid: sum, mean, last"):
        make_env("hammer", "joint_pd", env_settings={"reward_aggregation": "stack"})


@pytest.mark.parametrize("controller", list(CONTROLLERS))
def test_algorithm_selects_the_controllers_defaults(controller):
    """make_env(..., algorithm="sac") has SAC's action bounds (and for inverse dynamics
    SAC's scale and Kp); the default is PPO's, and a setting given overrides either."""
    for algorithm in ("ppo", "sac"):
        expected = controller_defaults(controller, algorithm)
        env = make_env("hammer", controller, algorithm=algorithm)
        high = env.action_spec.space.high[0].numpy()
        np.testing.assert_allclose(high[: np.size(expected["bound"])], expected["bound"], 1e-6)
        for name in expected.keys() - {"bound"}:
            assert getattr(env.transform, name) == expected[name], name
    default = make_env("hammer", controller).action_spec.space.high
    assert torch.equal(
        default, make_env("hammer", controller, algorithm="ppo").action_spec.space.high
    )
    bound = make_env(
        "hammer", controller, algorithm="sac", controller_settings={"bound": 0.3}
    ).action_spec.space.high
    assert torch.all(bound[0, :6] == 0.3)
    with pytest.raises(ValueError, match="unknown algorithm 'a2c'; valid algorithms: ppo, sac"):
        make_env("hammer", controller, algorithm="a2c")


def test_a_second_controller_is_refused():
    """Two controllers on one env (in a Compose, appended, or inserted) raise, naming
    both; other transforms stack with a controller as before."""
    base = TASKS["hammer"](1)
    pd, impedance = CONTROLLERS["joint_pd"], CONTROLLERS["impedance"]
    with pytest.raises(InputError, match="an env takes one controller, got .*JointPDController"):
        TransformedEnv(base, Compose(pd(), impedance()))
    with pytest.raises(InputError, match="ImpedanceController"):
        make_env("hammer", "joint_pd").append_transform(impedance())
    with pytest.raises(InputError, match="ImpedanceController"):
        make_env("hammer", "joint_pd").insert_transform(0, impedance())
    env = TransformedEnv(TASKS["hammer"](1), Compose(pd(), RewardSum()))
    assert env.rollout(3).shape == (1, 3)


@pytest.mark.skipif(
    torch.cuda.is_available(), reason="the error it checks is raised only where CUDA is missing"
)
def test_cuda_without_cuda_says_what_to_install():
    with pytest.raises(InputError, match="needs a CUDA build of torch|finds no GPU") as error:
        make_env("hammer", "torque", device="cuda")
    assert "device='cpu'" in str(error.value)
    if torch.version.cuda is None:
        assert "install torch built for your CUDA version" in str(error.value)
