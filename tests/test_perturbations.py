"""The world unlike the controller's model (`envs/perturbations.py`): each perturbation
does what it claims to the physics, and nothing when left at its default."""

import mujoco
import numpy as np
import pytest
import torch
from torchrl.envs import TransformedEnv

from torchrl_actionspaces import make_env
from torchrl_actionspaces.envs import HammerEnv, PegInsertionEnv, PushingEnv
from torchrl_actionspaces.errors import InputError
from torchrl_actionspaces.robot.arm import NUM_JOINTS, TOOL_SITES
from torchrl_actionspaces.transforms import InverseDynamicsController

RNG = np.random.default_rng(0)


class HoldStill:
    """A policy whose action is always 0 (a controller's hold of its setpoint)."""

    def __init__(self, shape: torch.Size) -> None:
        self.zero = torch.zeros(shape)

    def __call__(self, td):
        return td.set("action", self.zero)


def arm_state(env, q: np.ndarray, qdot: np.ndarray) -> mujoco.MjData:
    """World 0 of `env` at arm state (q, qdot), forward computed, as an MjData."""
    env.qpos[0, :NUM_JOINTS], env.qvel[0, :NUM_JOINTS] = q, qdot
    env.forward([0])
    return env.data(0)


def test_a_payload_adds_a_point_masss_at_the_tool_site_to_the_mass_matrix():
    """With m_p = 1 kg at the tool site, H(q) - H_nominal(q) = m_p J_p^T J_p, J_p the
    site's translational Jacobian: the point mass's kinetic energy 1/2 m_p |J_p qdot|^2.
    Both sides are computed in double precision from one state: 1e-9 relative."""
    nominal, loaded = HammerEnv(), HammerEnv(payload_kg=1.0)
    site = nominal.model.site(TOOL_SITES[nominal.tool]).id
    tool = nominal.model.body("tool").id
    assert loaded.model.body_mass[tool] == pytest.approx(nominal.model.body_mass[tool] + 1.0)
    for _ in range(3):
        q = RNG.uniform(-1.5, 1.5, NUM_JOINTS)
        masses = []
        for env in (nominal, loaded):
            data = arm_state(env, q, np.zeros(NUM_JOINTS))
            full = np.zeros((env.model.nv, env.model.nv))
            mujoco.mj_fullM(env.model, data, full)
            masses.append(full[:NUM_JOINTS, :NUM_JOINTS])
        data = arm_state(nominal, q, np.zeros(NUM_JOINTS))
        jacp = np.zeros((3, nominal.model.nv))
        mujoco.mj_jacSite(nominal.model, data, jacp, None, site)
        expected = jacp[:, :NUM_JOINTS].T @ jacp[:, :NUM_JOINTS]
        np.testing.assert_allclose(masses[1] - masses[0], expected, rtol=1e-9, atol=1e-9)


def test_an_unmodelled_payload_makes_a_gravity_compensated_hold_sag():
    """Inverse dynamics holding pushing's start pose (action 0, gravity on): its model
    compensates the arm's gravity exactly, so the nominal tool stays within 1 um over
    2 s; a 1 kg payload it does not model pulls the tool down until the PD term carries
    it (more than 5 mm here), and the controller then runs on its own model."""
    for payload in (0.0, 1.0):
        env = TransformedEnv(PushingEnv(payload_kg=payload, seed=0), InverseDynamicsController())
        base = env.base_env
        site = base.model.site(TOOL_SITES[base.tool]).id
        start = env.reset()
        before = base.site_pos(site)[0]
        hold = HoldStill(env.action_spec.shape)
        env.rollout(20, hold, auto_reset=False, tensordict=start)
        moved = base.site_pos(site)[0] - before
        if payload:
            assert -moved[2] > 5e-3 and env.transform._simulation is None
        else:
            assert np.abs(moved).max() < 1e-6 and env.transform._simulation is not None


@pytest.mark.parametrize("gain", [0.9, 1.1])
def test_torque_gain_scales_the_torque_the_joints_receive(gain):
    """actuator_force = gain x the commanded torque, exactly."""
    env = HammerEnv(torque_gain=gain)
    env.reset()
    torque = RNG.uniform(-30, 30, (1, NUM_JOINTS))  # within every limit
    env.substep(torque)
    np.testing.assert_allclose(env.data(0).actuator_force[:NUM_JOINTS], gain * torque[0])


def test_friction_and_damping_scale_the_world_only():
    """Every geom's sliding friction x 0.5; the arm's damping torque -b qdot x 2."""
    nominal = PegInsertionEnv()
    env = PegInsertionEnv(friction_scale=0.5, damping_scale=2.0)
    np.testing.assert_array_equal(
        env.model.geom_friction[:, 0], 0.5 * nominal.model.geom_friction[:, 0]
    )
    np.testing.assert_array_equal(
        env.model.geom_friction[:, 1:], nominal.model.geom_friction[:, 1:]
    )
    q, qdot = RNG.uniform(-1, 1, NUM_JOINTS), RNG.uniform(-2, 2, NUM_JOINTS)
    damper = [arm_state(e, q, qdot).qfrc_damper[:NUM_JOINTS] for e in (nominal, env)]
    assert np.abs(damper[0]).min() > 0
    np.testing.assert_allclose(damper[1], 2.0 * damper[0], rtol=1e-12)


@pytest.mark.parametrize("delay", [0, 1, 2])
def test_a_delay_shifts_the_torque_sequence(delay):
    """Commanded u_0..u_5 are applied as u_{k - delay}, the first command standing in
    before it; a reset starts the line again."""
    env = HammerEnv(actuation_delay_substeps=delay)
    env.reset()
    for _ in range(2):  # an episode, then one after a reset
        commanded = RNG.uniform(-20, 20, (6, 1, NUM_JOINTS))
        applied = []
        for torque in commanded:
            env.substep(torque)
            applied.append(env.data(0).actuator_force[:NUM_JOINTS].copy())
        expected = [commanded[max(k - delay, 0), 0] for k in range(6)]
        np.testing.assert_allclose(np.array(applied), np.array(expected))
        env.reset_worlds([0])


def test_a_checkpointed_world_keeps_its_delayed_torques():
    """world_state / set_world_state carry the commands in the delay line."""
    env = HammerEnv(num_envs=2, actuation_delay_substeps=2)
    env.reset()
    env.substep(RNG.uniform(-20, 20, (2, NUM_JOINTS)))
    saved = env.world_state([0, 1])
    later = RNG.uniform(-20, 20, (2, NUM_JOINTS))
    env.substep(later)
    first = env.data(1).actuator_force[:NUM_JOINTS].copy()
    env.set_world_state([0, 1], saved)
    env.substep(later)
    np.testing.assert_array_equal(env.data(1).actuator_force[:NUM_JOINTS], first)


def test_observation_noise_has_its_std_and_leaves_the_worlds_alone():
    """Noise of std sigma_i per entry (sample std within 5% over 4,000 draws); the same
    seed gives the same noise, and the start states are those without noise."""
    clean = HammerEnv(num_envs=8, seed=3)
    std = np.linspace(0.01, 0.1, clean.observation_size)
    noisy = HammerEnv(num_envs=8, seed=3, observation_noise_std=std)
    twin = HammerEnv(num_envs=8, seed=3, observation_noise_std=std)
    first, again, without = noisy.reset(), twin.reset(), clean.reset()
    assert (first["observation"] == again["observation"]).all()
    np.testing.assert_array_equal(noisy.qpos, clean.qpos)
    draws = np.concatenate(
        [noisy.raw_output()["observation"] - noisy._observation() for _ in range(500)]
    )
    np.testing.assert_allclose(draws.std(0), std, rtol=0.05)
    assert not (without["observation"] == first["observation"]).all()


@pytest.mark.parametrize(
    "setting",
    [
        {"payload_kg": -1.0},
        {"friction_scale": 0.0},
        {"damping_scale": float("nan")},
        {"torque_gain": -1.0},
        {"actuation_delay_substeps": 1.5},
        {"actuation_delay_substeps": -1},
        {"observation_noise_std": [0.1, 0.2]},
        {"observation_noise_std": -0.1},
    ],
)
def test_impossible_perturbations_are_refused(setting):
    with pytest.raises(InputError):
        make_env("hammer", "impedance", num_envs=1, env_settings=setting)


def test_the_defaults_change_nothing():
    """Every perturbation at its default: the world's model is the unperturbed one."""
    default = HammerEnv()
    explicit = HammerEnv(
        payload_kg=0.0, friction_scale=1.0, damping_scale=1.0, torque_gain=1.0,
        actuation_delay_substeps=0, observation_noise_std=0.0,
    )  # fmt: skip
    for field in ("body_mass", "body_inertia", "geom_friction", "dof_damping", "actuator_gainprm"):
        np.testing.assert_array_equal(getattr(default.model, field), getattr(explicit.model, field))
    assert explicit._delay is None and explicit._noise_std is None


def peak_joint_speed(controller: str, **settings) -> float:
    """Peg insertion, 8 worlds: three policy steps of small seeded random actions, then
    seventeen holding the setpoint; the largest joint speed (rad/s) at the end."""
    env = make_env(
        "peg_insertion", controller, num_envs=8, seed=0, env_settings=settings
    )
    torch.manual_seed(0)
    td = env.reset()
    for t in range(20):
        shape = env.action_spec.shape
        td["action"] = 0.3 * torch.randn(shape) if t < 3 else torch.zeros(shape)
        td = env.step(td)["next"]
    return float(np.abs(env.base_env.qvel[:, :NUM_JOINTS]).max())


@pytest.mark.parametrize("controller", ["inverse_dynamics", "impedance"])
def test_a_torque_gain_over_one_overcancels_the_damping_the_model_compensates(controller):
    """Inverse dynamics and impedance cancel the joint damping their model holds (D qdot):
    with 10% more torque than commanded the arm has net negative damping and its joint
    speeds grow after a few random actions (over 1 rad/s where the nominal arm settles
    under 0.05), the world's damping 10% lower does the same, and the gain with the
    world's damping raised by as much settles as the nominal arm does."""
    nominal = peak_joint_speed(controller)
    assert nominal < 0.05
    assert peak_joint_speed(controller, torque_gain=1.1) > 1.0
    assert peak_joint_speed(controller, damping_scale=0.9) > 1.0
    assert peak_joint_speed(controller, torque_gain=1.1, damping_scale=1.1) < 0.05
