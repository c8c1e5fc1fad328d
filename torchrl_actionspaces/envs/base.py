"""The batched MuJoCo base env every task subclasses.

One env holds `num_envs` worlds in one process, with `batch_size=[num_envs]`, stepped
together in C by a `mujoco.batch.Batch` (one MjModel, one MjData per world, bit-identical
to a loop of mj_step over the worlds). Its action is joint torque (N m, shape
(num_envs, 7)) held for one 100 Hz controller substep of `physics_steps_per_substep`
physics steps.

Besides the TorchRL `_step`, the env has a raw-array API (`substep`, `qpos`, `qvel`) that
controller transforms use to run the substeps of a policy step without a TensorDict per
substep; the reward of all substeps since the last output is summed into the next one.

`render` draws a world offscreen from a camera of the scene; each task scene has one
named after it (`hammer`, ...) that frames the arm and the task objects.

A task subclass provides the scene (`scene`, `tool`, `gravity`), the episode length in
substeps, the start state (`_initial_state`), the observation, the per-substep reward
r(state) (multiplied by the substep duration 0.01 s here) and the metric.
"""

from __future__ import annotations

from collections.abc import Sequence

import mujoco
import mujoco.batch
import numba
import numpy as np
import torch
from tensordict import TensorDict, TensorDictBase
from torchrl.data import Bounded, Categorical, Composite, Unbounded
from torchrl.envs import EnvBase

from torchrl_actionspaces.envs.perturbations import DelayLine, check_perturbations, perturb_world
from torchrl_actionspaces.envs.render import SceneRenderer
from torchrl_actionspaces.errors import InputError
from torchrl_actionspaces.robot.arm import NUM_JOINTS, TOOL_SITES, TORQUE_LIMIT_NM, scene_model
from torchrl_actionspaces.robot.rotations import cross

SUBSTEP_DT_S = 0.01
# MuJoCo's "Nan, Inf or huge value in QPOS/QVEL/QACC" (consecutive in mjtWarning), after
# which it resets the data to qpos0; mjWarningStat is (lastinfo, number)
_DIVERGENCE_SLICE = slice(
    int(mujoco.mjtWarning.mjWARN_BADQPOS), int(mujoco.mjtWarning.mjWARN_BADQACC) + 1
)
_WARNING_COUNT = 1
_BAD_QPOS, _BAD_QACC = _DIVERGENCE_SLICE.start, _DIVERGENCE_SLICE.stop - 1
OBS_JOINT_SCALE = 10.0
_STAGE_VEL = int(mujoco.mjtStage.mjSTAGE_VEL)
_STATE_INTEGRATION = int(mujoco.mjtState.mjSTATE_INTEGRATION)
REWARD_AGGREGATIONS = ("sum", "mean", "last")
NOISE_STREAM = 0x6E6F  # appended to the env's seeds: the observation noise's generator


def _usable_device(device: str | torch.device) -> torch.device:
    """`device` as a torch.device; InputError saying what to install when this torch
    build or machine cannot use it (CUDA on a CPU-only build, or without a GPU)."""
    try:
        device = torch.device(device)
    except (RuntimeError, TypeError) as error:
        raise InputError(f"unknown device {device!r}: {error}") from None
    if device.type == "cuda" and not torch.cuda.is_available():
        if torch.version.cuda is None:
            raise InputError(
                f"device={str(device)!r} needs a CUDA build of torch, and this one "
                f"({torch.__version__}) is CPU only: install torch built for your CUDA "
                "version (pip install torch from the CUDA index the PyTorch install page "
                "names) and an NVIDIA driver, or use device='cpu'"
            )
        raise InputError(
            f"device={str(device)!r} but torch {torch.__version__} (CUDA "
            f"{torch.version.cuda}) finds no GPU: check the NVIDIA driver (nvidia-smi), "
            "or use device='cpu'"
        )
    return device


class ArmTaskEnv(EnvBase):
    """Batched iiwa task env taking joint torques for one 100 Hz substep.

    Args:
        num_envs: number of worlds stepped together (the batch size).
        seed: seed of the env's random generator (start-state noise, task randomisation),
            or a sequence of K seeds: the worlds then form K equal blocks of
            num_envs / K, block k drawing from its own generator seeded seeds[k] (one
            block per agent when K agents train side by side).
        device: torch device of the output tensors.
        physics_steps_per_substep: physics steps per 0.01 s substep; the physics
            timestep is 0.01 s / this (1 as released; 5 gives 0.002 s).
        unstable_speed_rad_s: an arm joint faster than this marks the world unstable.
        physics_threads: threads stepping the worlds (0: one per core); results do not
            depend on it. 1, the default, is the fastest but for the torque and joint PD
            controllers on an otherwise idle machine, and another process holding a core
            stalls every step of a multi-threaded env.
        episode_substeps: 0.01 s substeps per episode; None: the task's (200 for peg
            insertion and pushing, 300 for hammering; the released hammering ran 310).
        torque_limit_nm: actuator limit (N m), one value or one per joint; None: the
            robot's 320, 320, 176, 176, 110, 40, 40 (released: 300 on every joint).
        robot_friction, tool_friction, scene_friction: sliding friction coefficient of
            the arm's, the tool's and the scene's geoms; None keeps the model's (MuJoCo's
            1.0 where the scene sets none). A contact uses the larger of its two geoms'.
        reward_aggregation: how an output's reward combines the substep rewards r dt
            since the last output, with TorchRL's `MultiAction` names: "sum" (the
            paper's), "mean" (over the substeps the world ran) or "last".
        payload_kg, friction_scale, damping_scale, torque_gain, actuation_delay_substeps:
            the world unlike the controller's model of it (`envs/perturbations.py`): a
            point mass (kg) at the tool site, all sliding friction x, the arm's joint
            damping x, the actuators' torque x, and the torque applied that many
            substeps late. The defaults (0, 1, 1, 1, 0) leave the world as modelled.
        observation_noise_std: standard deviation of Gaussian noise added to each
            observation entry (its units), one value or one per entry; 0: none. Drawn
            from a generator of its own, seeded with the env's seed.
    """

    scene: str
    tool: str
    gravity: bool
    episode_substeps: int
    observation_size: int
    # impedance action scales of the task: position (m), rotation (rad), position frame
    impedance_scales: tuple[float, float, str] = (0.9, 0.3, "world")
    # task arrays with one row per world that describe its episode (checkpointed)
    world_records: tuple[str, ...] = ()
    batch_locked = True

    def __init__(
        self,
        num_envs: int = 1,
        *,
        seed: int | Sequence[int] | None = None,
        device: str | torch.device = "cpu",
        physics_steps_per_substep: int = 1,
        unstable_speed_rad_s: float = 50.0,
        physics_threads: int = 1,
        episode_substeps: int | None = None,
        torque_limit_nm: float | Sequence[float] | None = None,
        robot_friction: float | None = None,
        tool_friction: float | None = None,
        scene_friction: float | None = None,
        reward_aggregation: str = "sum",
        payload_kg: float = 0.0,
        friction_scale: float = 1.0,
        damping_scale: float = 1.0,
        torque_gain: float = 1.0,
        actuation_delay_substeps: int = 0,
        observation_noise_std: float | Sequence[float] = 0.0,
    ) -> None:
        if not isinstance(num_envs, int) or isinstance(num_envs, bool) or num_envs < 1:
            raise InputError(f"num_envs must be a positive integer, got {num_envs!r}")
        if not isinstance(physics_steps_per_substep, int) or physics_steps_per_substep < 1:
            raise InputError(
                "physics_steps_per_substep must be a positive integer, "
                f"got {physics_steps_per_substep!r}"
            )
        if not unstable_speed_rad_s > 0:
            raise InputError(f"unstable_speed_rad_s must be positive, got {unstable_speed_rad_s}")
        if not isinstance(physics_threads, int) or physics_threads < 0:
            raise InputError(
                f"physics_threads must be a non-negative integer, got {physics_threads!r}"
            )
        if episode_substeps is not None:
            if not isinstance(episode_substeps, int) or episode_substeps < 1:
                raise InputError(
                    f"episode_substeps must be a positive integer, got {episode_substeps!r}"
                )
            self.episode_substeps = episode_substeps
        limit = TORQUE_LIMIT_NM if torque_limit_nm is None else torque_limit_nm
        limit = np.broadcast_to(np.asarray(limit, dtype=np.float64), (NUM_JOINTS,)).copy()
        if not (np.isfinite(limit).all() and (limit > 0).all()):
            raise InputError(f"torque_limit_nm must be positive and finite, got {torque_limit_nm}")
        if reward_aggregation not in REWARD_AGGREGATIONS:
            raise InputError(
                f"unknown reward_aggregation {reward_aggregation!r}; valid: "
                f"{', '.join(REWARD_AGGREGATIONS)}"
            )
        friction = {"robot": robot_friction, "tool": tool_friction, "scene": scene_friction}
        for part, value in friction.items():
            if value is not None and not value >= 0:
                raise InputError(f"{part}_friction must be non-negative, got {value}")
        check_perturbations(
            payload_kg, friction_scale, damping_scale, torque_gain, actuation_delay_substeps
        )
        super().__init__(device=_usable_device(device), batch_size=torch.Size([num_envs]))
        self.num_envs = num_envs
        self.physics_steps_per_substep = physics_steps_per_substep
        self.unstable_speed_rad_s = float(unstable_speed_rad_s)
        self.model = self._build_model(SUBSTEP_DT_S / physics_steps_per_substep)
        self.torque_limit_nm = limit
        self.model.actuator_ctrlrange[:NUM_JOINTS] = np.stack([-limit, limit], axis=1)
        set_sliding_friction(self.model, friction)
        perturb_world(
            self.model, self.model.site(TOOL_SITES[self.tool]).id, payload_kg=payload_kg,
            friction_scale=friction_scale, damping_scale=damping_scale, torque_gain=torque_gain,
        )  # fmt: skip
        self._delay = (
            DelayLine(num_envs, actuation_delay_substeps) if actuation_delay_substeps else None
        )
        noise = np.asarray(observation_noise_std, dtype=np.float64)
        if noise.ndim > 1 or noise.size not in (1, self.observation_size):
            raise InputError(
                f"observation_noise_std must be one value or {self.observation_size} "
                f"(one per observation entry), got shape {noise.shape}"
            )
        if not (np.isfinite(noise).all() and (noise >= 0).all()):
            raise InputError(f"observation_noise_std must be finite and >= 0, got {noise}")
        self._noise_std = np.broadcast_to(noise, (self.observation_size,)) if noise.any() else None
        # persistent: each world keeps its MjData, whose positions and velocities are
        # computed at the new state after every step (the next step reuses them)
        self.batch = mujoco.batch.Batch(
            self.model, num_envs, nthread=physics_threads, persistent=True
        )
        self._scratch = mujoco.MjData(self.model)
        # live (num_envs, ...) views: the state rows, and outputs refreshed after each call
        self._qpos = self.batch.bind("qpos")
        self._qvel = self.batch.bind("qvel")
        self._ctrl = self.batch.bind("ctrl")
        self._site_xpos = self.batch.bind("site_xpos")
        self._site_xmat = self.batch.bind("site_xmat")
        self._xmat = self.batch.bind("xmat")
        self._cvel = self.batch.bind("cvel")
        self._subtree_com = self.batch.bind("subtree_com")
        self._substep_count = np.zeros(num_envs, dtype=np.int64)
        self.reward_aggregation = reward_aggregation
        self._reward_sum = np.zeros(num_envs)
        self._reward_last = np.zeros(num_envs)  # the last substep's r dt ("last")
        self._output_substeps = np.zeros(num_envs, dtype=np.int64)  # count at the last output
        self._finished = np.zeros(num_envs, dtype=bool)
        self._unstable = np.zeros(num_envs, dtype=bool)
        self._started = np.zeros(num_envs, dtype=bool)  # reset (or set) since it was made
        self._none_unstable = np.zeros(num_envs, dtype=bool)  # read-only
        self._previous_qpos = np.empty_like(self._qpos)
        self._setup()
        self._make_specs()
        self.set_seed(seed)

    def _build_model(self, timestep_s: float) -> mujoco.MjModel:
        """The simulated world; tasks with a generated scene override this."""
        return scene_model(self.scene, self.tool, gravity=self.gravity, timestep_s=timestep_s)

    # --- task interface -------------------------------------------------------------
    def _setup(self) -> None:
        """Look up the ids the task needs (sites, joints) once the model exists."""

    def _initial_state(self, index: int, data: mujoco.MjData) -> None:
        """Write world `index`'s start state into `data` (after mj_resetData)."""
        raise NotImplementedError

    def _observation(self) -> np.ndarray:
        """Observation of every world, (num_envs, observation_size)."""
        raise NotImplementedError

    def _substep_reward(self) -> np.ndarray:
        """r(state) of every world after a substep, (num_envs,), per second."""
        raise NotImplementedError

    def _metric(self) -> np.ndarray:
        """Task score of every world's current state, (num_envs,)."""
        raise NotImplementedError

    # --- raw-array API ------------------------------------------------------------------
    @property
    def qpos(self) -> np.ndarray:
        """Generalised positions of every world, (num_envs, nq); the arm is [:, :7]."""
        return self._qpos

    @property
    def qvel(self) -> np.ndarray:
        """Generalised velocities of every world, (num_envs, nv); the arm is [:, :7]."""
        return self._qvel

    def substep(self, torque_nm: np.ndarray) -> None:
        """Hold `torque_nm` (num_envs, 7), clipped to the limits, for one 0.01 s substep.

        Finished worlds are not stepped. A world whose state becomes non-finite, that
        raises MuJoCo's bad qpos/qvel/qacc warning (after which MuJoCo resets it to
        qpos0) or whose arm spins faster than `unstable_speed_rad_s` is put back to its
        previous state at rest, marked unstable and finished. Positions and velocities
        (site poses, body velocities) are those of the new state.
        """
        self.advance(self.apply_torque(torque_nm))

    def apply_torque(self, torque_nm: np.ndarray) -> bool:
        """ctrl = clip(torque, -limit, limit) (N m, (num_envs, 7)) and the positions saved
        for `advance`; returns whether any world is finished."""
        return clip_and_save(torque_nm, *self.torque_arrays())

    def torque_arrays(self) -> tuple[np.ndarray, ...]:
        """The live arrays `apply_torque` reads and writes after the torque, in
        `clip_and_save`'s order (limit, ctrl, qpos, previous_qpos, finished), for a
        compiled controller kernel that applies its torque itself."""
        return self.torque_limit_nm, self._ctrl, self._qpos, self._previous_qpos, self._finished

    def advance(self, any_finished: bool) -> None:
        """The substep after `apply_torque`: step the worlds not finished, check for
        divergence, accumulate the reward (see `substep`)."""
        previous_qpos = self._previous_qpos
        active = np.flatnonzero(~self._finished) if any_finished else None
        if self._delay is not None:
            self._delay.shift(self._ctrl)
        if active is None or active.size:
            self.batch.step(ids=active, nstep=self.physics_steps_per_substep, stage=_STAGE_VEL)
        batch = self.batch
        may_have_diverged = any_diverged(
            self._qvel, batch.warning, batch.state, self.unstable_speed_rad_s
        )
        unstable = self._diverged() if may_have_diverged else self._none_unstable
        if may_have_diverged:
            unstable &= ~self._finished
            restore = np.flatnonzero(unstable)
            batch.warning[restore] = 0
            self._qpos[restore] = previous_qpos[restore]
            self._qvel[restore] = 0.0
            batch.forward(ids=restore, stage=_STAGE_VEL)
            flags = self._unstable  # in place: setting an nn.Module attribute costs more
            flags |= unstable
        accumulate_reward(
            self._substep_reward(), unstable, self.episode_substeps,
            self._substep_count, self._reward_sum, self._reward_last, self._finished,
        )  # fmt: skip

    def _diverged(self) -> np.ndarray:
        """Worlds with a divergence warning, a non-finite state or a joint too fast."""
        unstable = self.batch.warning[:, _DIVERGENCE_SLICE, _WARNING_COUNT].any(1)
        unstable |= ~(np.isfinite(self._qpos).all(1) & np.isfinite(self._qvel).all(1))
        with np.errstate(invalid="ignore"):
            unstable |= ~(np.abs(self._qvel[:, :NUM_JOINTS]).max(1) <= self.unstable_speed_rad_s)
        return unstable

    # --- helpers for tasks -----------------------------------------------------------
    def site_pos(self, site_id: int) -> np.ndarray:
        """World position (m) of a site in every world, (num_envs, 3)."""
        return self._site_xpos[:, site_id].copy()

    def site_mat(self, site_id: int) -> np.ndarray:
        """World orientation of a site in every world, (num_envs, 3, 3)."""
        return self._site_xmat[:, site_id].reshape(self.num_envs, 3, 3).copy()

    def body_mat(self, body_id: int) -> np.ndarray:
        """World orientation of a body in every world, (num_envs, 3, 3)."""
        return self._xmat[:, body_id].reshape(self.num_envs, 3, 3).copy()

    def site_velocity(self, site_id: int) -> np.ndarray:
        """Linear (m/s) and angular (rad/s) velocity of a site, world frame, (num_envs, 6).

        From the body's com-based velocity (cvel: angular w, linear v at the subtree
        centre of mass c of its root): v_site = v + w x (x_site - c), as mj_objectVelocity.
        """
        body = int(self.model.site_bodyid[site_id])
        root = int(self.model.body_rootid[body])
        angular = self._cvel[:, body, :3]
        offset = self._site_xpos[:, site_id] - self._subtree_com[:, root]
        linear = self._cvel[:, body, 3:] + cross(angular, offset)
        return np.concatenate([linear, angular], axis=1)

    def forward(self, indices=None) -> None:
        """Recompute positions and velocities of the worlds `indices` (all: None) after
        their state (qpos, qvel, or a `batch.bind`'s mocap_pos, qfrc_applied) was set."""
        ids = None if indices is None else np.asarray(list(indices), dtype=np.int64)
        self.batch.forward(ids=ids, stage=_STAGE_VEL)

    def data(self, index: int) -> mujoco.MjData:
        """A copy of world `index` as an MjData (state and the fields of its last step),
        to inspect or render; writing to it does not change the world."""
        return self.batch.get_data(index)

    def render(
        self, index: int = 0, *, camera: str | None = None, width: int = 480, height: int = 360
    ) -> np.ndarray:
        """World `index` seen from `camera` (default: the task's camera, named after its
        scene), as uint8 RGB pixels (height, width, 3), once the world has been reset
        (InputError before). Needs offscreen OpenGL (EGL or OSMesa, see
        `torchrl_actionspaces.envs.render`); training does not."""
        if not 0 <= index < self.num_envs:
            raise InputError(f"index must be in [0, {self.num_envs}), got {index}")
        if not self._started[index]:  # MuJoCo's unset state: a black frame
            raise InputError(
                f"world {index} has not been reset: call env.reset() before rendering it"
            )
        if self.__dict__.get("_scene_renderer") is None:
            self.__dict__["_scene_renderer"] = SceneRenderer(self.model)
        renderer = self.__dict__["_scene_renderer"]
        return renderer(self.data(index), self.scene if camera is None else camera, height, width)

    def close(self, *, raise_if_closed: bool = True) -> None:
        renderer = self.__dict__.pop("_scene_renderer", None)
        if renderer is not None:
            renderer.close()
        super().close(raise_if_closed=raise_if_closed)

    def joint_observation(self) -> np.ndarray:
        """10 q and 10 qdot of the arm (original code's scaling), (num_envs, 14)."""
        return OBS_JOINT_SCALE * np.concatenate(
            [self._qpos[:, :NUM_JOINTS], self._qvel[:, :NUM_JOINTS]], axis=1
        )

    # --- TorchRL interface -----------------------------------------------------------
    def _make_specs(self) -> None:
        n = self.num_envs
        f32 = torch.float32
        self.observation_spec = Composite(
            observation=Unbounded((n, self.observation_size), dtype=f32, device=self.device),
            q=Unbounded((n, NUM_JOINTS), dtype=f32, device=self.device),
            qdot=Unbounded((n, NUM_JOINTS), dtype=f32, device=self.device),
            metric=Unbounded((n, 1), dtype=f32, device=self.device),
            unstable=Categorical(2, (n, 1), dtype=torch.bool, device=self.device),
            shape=(n,),
            device=self.device,
        )
        limit = torch.as_tensor(self.torque_limit_nm, dtype=f32)
        self.action_spec = Bounded(
            low=-limit.expand(n, NUM_JOINTS),
            high=limit.expand(n, NUM_JOINTS),
            shape=(n, NUM_JOINTS),
            dtype=f32,
            device=self.device,
        )
        self.reward_spec = Unbounded((n, 1), dtype=f32, device=self.device)
        self.done_spec = Composite(
            done=Categorical(2, (n, 1), dtype=torch.bool, device=self.device),
            terminated=Categorical(2, (n, 1), dtype=torch.bool, device=self.device),
            truncated=Categorical(2, (n, 1), dtype=torch.bool, device=self.device),
            shape=(n,),
            device=self.device,
        )

    def raw_output(self) -> dict[str, np.ndarray]:
        """Every world's observation, metric, reward of the substeps since the last output
        (their sum, mean or last, `reward_aggregation`; then reset), `finished` and
        `unstable` flags, as arrays with a leading num_envs axis."""
        if self.reward_aggregation == "sum":
            reward = self._reward_sum.copy()
        elif self.reward_aggregation == "mean":  # a world that did not run gets 0
            ran = self._substep_count - self._output_substeps
            reward = self._reward_sum / np.maximum(ran, 1)
        else:
            reward = self._reward_last.copy()
        observation = self._observation()
        if self._noise_std is not None:
            observation = observation + self._noise_rng.normal(
                0.0, self._noise_std, observation.shape
            )
        out = {
            "observation": observation,
            "metric": self._metric(),
            "reward": reward,
            "finished": self._finished.copy(),
            "unstable": self._unstable.copy(),
        }
        self._reward_sum[:] = 0.0
        self._reward_last[:] = 0.0
        self._output_substeps[:] = self._substep_count
        return out

    def _output(self, with_reward: bool) -> TensorDictBase:
        raw = self.raw_output()
        n, k = self.num_envs, self.observation_size
        # one float32 and one bool buffer, split into the entries (one copy each)
        floats = torch.from_numpy(
            np.concatenate(
                [
                    raw["observation"],
                    self._qpos[:, :NUM_JOINTS],
                    self._qvel[:, :NUM_JOINTS],
                    raw["metric"][:, None],
                    raw["reward"][:, None],
                ],
                axis=1,
                dtype=np.float32,
            )
        ).to(self.device)
        flags = torch.from_numpy(
            np.stack([raw["finished"], raw["finished"], raw["unstable"], np.zeros(n, bool)], 1)
        ).to(self.device)
        observation, q, qdot, metric, reward = floats.split([k, NUM_JOINTS, NUM_JOINTS, 1, 1], 1)
        done, truncated, unstable, terminated = flags.split(1, 1)
        out = {
            "observation": observation,
            "q": q,
            "qdot": qdot,
            "metric": metric,
            "done": done,
            "truncated": truncated,
            "unstable": unstable,
            "terminated": terminated,
        }
        if with_reward:
            out["reward"] = reward
        # every entry has the batch size and device already: skip TensorDict's checks
        return TensorDict._new_unsafe(out, batch_size=self.batch_size, device=self.device)

    def _step(self, tensordict: TensorDictBase) -> TensorDictBase:
        action = tensordict.get("action")
        check_float(action, "torque action")
        if action.shape != (self.num_envs, NUM_JOINTS):
            raise ValueError(
                f"torque action must have shape ({self.num_envs}, {NUM_JOINTS}), "
                f"got {tuple(action.shape)}"
            )
        torque = action.detach().cpu().numpy().astype(np.float64)
        check_finite(torque, "torque action")
        self.substep(torque)
        return self._output(with_reward=True)

    def reset_worlds(self, indices) -> None:
        """Put the worlds `indices` at a fresh start state (task distribution, self.rng)."""
        index = np.asarray(list(indices), dtype=np.int64)
        d = self._scratch
        for i in index:
            self.rng = self._rngs[i // self._block_size]
            mujoco.mj_resetData(self.model, d)
            self._initial_state(int(i), d)
            mujoco.mj_getState(self.model, d, self.batch.state[i], _STATE_INTEGRATION)
        if index.size:
            self.batch.warning[index] = 0
            self.batch.forward(ids=index, stage=_STAGE_VEL)
        self._substep_count[index] = 0
        self._reward_sum[index] = 0.0
        self._reward_last[index] = 0.0
        self._output_substeps[index] = 0
        self._finished[index] = False
        self._unstable[index] = False
        self._started[index] = True
        if self._delay is not None:
            self._delay.restart(index)

    def _reset(self, tensordict: TensorDictBase | None = None, **kwargs) -> TensorDictBase:
        mask = None if tensordict is None else tensordict.get("_reset", None)
        if mask is None:
            self.reset_worlds(range(self.num_envs))
        else:
            self.reset_worlds(np.flatnonzero(mask.reshape(self.num_envs).cpu().numpy()))
        return self._output(with_reward=False)

    def set_seed(
        self, seed: int | Sequence[int] | None = None, static_seed: bool = False
    ) -> int | None:
        """Seed the worlds' generators: one seed, or one per block of worlds (see `seed`)."""
        if isinstance(seed, Sequence):
            self._set_seed(seed)
            return None
        return super().set_seed(seed, static_seed)

    def _set_seed(self, seed: int | Sequence[int] | None) -> None:
        seeds = list(seed) if isinstance(seed, Sequence) else [seed]
        if not seeds or self.num_envs % len(seeds):
            raise InputError(
                f"{len(seeds)} seeds cannot split {self.num_envs} worlds into equal blocks"
            )
        self._rngs = [np.random.default_rng(s) for s in seeds]
        self._block_size = self.num_envs // len(seeds)
        self.rng = self._rngs[0]
        # observation noise: its own stream, so the worlds' draws stay those without it
        self._noise_rng = np.random.default_rng(
            None if None in seeds else [*map(int, seeds), NOISE_STREAM]
        )

    def world_state(self, indices: Sequence[int]) -> dict[str, np.ndarray]:
        """Everything the future of the worlds `indices` depends on, as arrays with one
        row per world: the MuJoCo integration state (positions, velocities, controls,
        solver warm start, mocap poses), divergence warnings, the episode's substep
        count, the rewards since the last output, the finished and unstable flags,
        and the task's `world_records`."""
        index = np.asarray(list(indices), dtype=np.int64)
        state = {
            "physics": self.batch.state[index].copy(),
            "warning": self.batch.warning[index].copy(),
            "substep_count": self._substep_count[index].copy(),
            "reward_sum": self._reward_sum[index].copy(),
            "reward_last": self._reward_last[index].copy(),
            "output_substeps": self._output_substeps[index].copy(),
            "finished": self._finished[index].copy(),
            "unstable": self._unstable[index].copy(),
        }
        for name in self.world_records:
            state[name] = getattr(self, name)[index].copy()
        if self._delay is not None:  # (worlds, delay, 7), oldest first
            state["delay_queue"] = self._delay.queue[:, index].transpose(1, 0, 2).copy()
            state["delay_fresh"] = self._delay.fresh[index].copy()
        return state

    def set_world_state(self, indices: Sequence[int], state: dict[str, np.ndarray]) -> None:
        """Put the worlds `indices` in `state` (from `world_state`, one row per world)."""
        index = np.asarray(list(indices), dtype=np.int64)
        self.batch.state[index] = state["physics"]
        self.batch.warning[index] = state["warning"]
        self._substep_count[index] = state["substep_count"]
        self._reward_sum[index] = state["reward_sum"]
        self._reward_last[index] = state["reward_last"]
        self._output_substeps[index] = state["output_substeps"]
        self._finished[index] = state["finished"]
        self._unstable[index] = state["unstable"]
        self._started[index] = True
        for name in self.world_records:
            getattr(self, name)[index] = state[name]
        if self._delay is not None:
            self._delay.queue[:, index] = state["delay_queue"].transpose(1, 0, 2)
            self._delay.fresh[index] = state["delay_fresh"]
        self.batch.forward(ids=index, stage=_STAGE_VEL)

    def rng_state(self) -> list[dict]:
        """The state of each block's generator, then the observation noise's if there is
        noise (for checkpoints)."""
        return [rng.bit_generator.state for rng in self._state_rngs()]

    def set_rng_state(self, state: list[dict]) -> None:
        for rng, saved in zip(self._state_rngs(), state, strict=True):
            rng.bit_generator.state = saved

    def _state_rngs(self) -> list[np.random.Generator]:
        return self._rngs + ([self._noise_rng] if self._noise_std is not None else [])


@numba.njit(cache=True)
def clip_and_save(
    torque_nm: np.ndarray,
    limit_nm: np.ndarray,
    ctrl: np.ndarray,
    qpos: np.ndarray,
    previous_qpos: np.ndarray,
    finished: np.ndarray,
) -> bool:
    """Before a substep: ctrl[:, :7] = clip(torque, -limit, limit) (N m), previous_qpos
    = qpos; returns whether any world is finished."""
    any_finished = False
    for n in range(torque_nm.shape[0]):
        for j in range(NUM_JOINTS):
            u = torque_nm[n, j]  # as np.clip, NaN stays NaN
            ctrl[n, j] = -limit_nm[j] if u < -limit_nm[j] else limit_nm[j] if u > limit_nm[j] else u
        previous_qpos[n] = qpos[n]
        any_finished |= finished[n]
    return any_finished


@numba.njit(cache=True)
def any_diverged(
    qvel: np.ndarray, warning: np.ndarray, state: np.ndarray, speed_limit_rad_s: float
) -> bool:
    """Cheap test over all worlds: an arm joint faster than the limit (rad/s), a bad
    qpos/qvel/qacc warning counted or a non-finite state number."""
    for n in range(qvel.shape[0]):
        for j in range(NUM_JOINTS):
            if not abs(qvel[n, j]) <= speed_limit_rad_s:
                return True
        for w in range(_BAD_QPOS, _BAD_QACC + 1):
            if warning[n, w, _WARNING_COUNT]:
                return True
        for k in range(state.shape[1]):
            if not np.isfinite(state[n, k]):
                return True
    return False


@numba.njit(cache=True)
def accumulate_reward(
    reward: np.ndarray,
    unstable: np.ndarray,
    episode_substeps: int,
    count: np.ndarray,
    reward_sum: np.ndarray,
    reward_last: np.ndarray,
    finished: np.ndarray,
) -> None:
    """For each world not finished before this substep: reward_last = r 0.01 s (r in
    per second; 0 where the substep made it unstable), reward_sum += reward_last,
    count += 1, and it finishes when count reaches episode_substeps or it became
    unstable."""
    for n in range(reward.shape[0]):
        if finished[n]:
            continue
        count[n] += 1
        reward_last[n] = 0.0 if unstable[n] else reward[n] * SUBSTEP_DT_S
        reward_sum[n] += reward_last[n]
        finished[n] = count[n] >= episode_substeps or unstable[n]


def set_sliding_friction(model: mujoco.MjModel, friction: dict[str, float | None]) -> None:
    """Set the sliding friction of the geoms of each part ("robot": bodies link0-link7,
    "tool": the tool body, "scene": the rest) whose value is not None."""
    robot = {model.body(f"link{i}").id for i in range(NUM_JOINTS + 1)}
    tool = model.body("tool").id
    for geom in range(model.ngeom):
        body = int(model.geom_bodyid[geom])
        part = "robot" if body in robot else "tool" if body == tool else "scene"
        if friction[part] is not None:
            model.geom_friction[geom, 0] = friction[part]


def check_finite(values: np.ndarray, what: str) -> None:
    """Raise ValueError naming the env indices whose row of `values` is not finite."""
    bad = ~np.isfinite(values).reshape(values.shape[0], -1).all(1)
    if bad.any():
        raise ValueError(f"non-finite {what} for env index(es) {np.flatnonzero(bad).tolist()}")


def check_float(values: torch.Tensor, what: str) -> None:
    """Raise TypeError unless `values` is a floating-point tensor."""
    if not torch.is_floating_point(values):
        raise TypeError(f"{what} must be a floating-point tensor, got {values.dtype}")
