"""What the controllers share: the substep loop, the robot model, the action spec, and
the setpoint classes they derive from.

A controller is a TorchRL `Transform` placed closest to the base env. One policy
action at time t_k becomes a setpoint, computed once from the action and the state at
t_k; then, for each of the `substeps` 100 Hz substeps, a torque recomputed from the
current state (closed loop, zero-order hold on the setpoint):

    setpoint = setpoint(action, state(t_k))
    for each substep: u = clip(control(setpoint, state), -torque_limit, torque_limit)

The controller owns an MjModel of the arm and tool only, from which it computes the
model quantities (H, C + G, G, the tool-site Jacobian and pose) for every env in one
batched MuJoCo call: it is a pure function of state and setpoint. Where its model is the
simulated robot it reads them from the simulation's worlds instead (`model.py`).

The substeps run on the base env's raw arrays (`ArmTaskEnv.substep`): the inverse
transform runs the first `substeps - 1` and hands the base env the torque of the last,
so a policy step costs one TensorDict round trip. Where the controller reads the
simulation's quantities, each of those substeps is one compiled call of the controller
(`fused_torque`: the quantities, its law and the torque clip) and one of the base env
(`ArmTaskEnv.advance`: the physics, the divergence check, the reward); the last
substep's torque is that call's too.

The setpoint classes: a joint setpoint (`JointSetpointController`: joint PD, inverse
dynamics) and a tool-site pose setpoint (`PoseSetpointController`: impedance, OSC,
variable impedance), each computed once per policy step from the action and the state
at t_k, and the gain helpers of the laws they feed.
"""

from __future__ import annotations

from collections.abc import Callable
from typing import ClassVar

import mujoco
import mujoco.batch
import numpy as np
import torch
from tensordict import TensorDictBase
from torchrl.data import Bounded, Composite, TensorSpec
from torchrl.envs import Compose, Transform, TransformedEnv

from torchrl_actionspaces.envs.base import SUBSTEP_DT_S, ArmTaskEnv, check_finite, check_float
from torchrl_actionspaces.errors import InputError
from torchrl_actionspaces.robot.arm import (
    NUM_JOINTS,
    TOOL_SITES,
    TORQUE_LIMIT_NM,
    robot_model,
    subtree_mass,
)
from torchrl_actionspaces.robot.rotations import rotvec_to_mat
from torchrl_actionspaces.transforms.kernels import discrete_inertia, inverse_dynamics_torque
from torchrl_actionspaces.transforms.model import (
    KernelArrays,
    ModelQuantities,
    RobotState,
    simulation_matches,
)

_STAGE_POS = int(mujoco.mjtStage.mjSTAGE_POS)
_STAGE_VEL = int(mujoco.mjtStage.mjSTAGE_VEL)
INVERSE_DYNAMICS_FORMS = ("discrete", "continuous")
COMPENSATIONS = ("full", "rigid_body")


def checked_choice(setting: str, value: str, valid: tuple[str, ...]) -> str:
    """`value` if it is one of `valid`, else InputError naming `setting`."""
    if value not in valid:
        raise InputError(f"unknown {setting} {value!r}; valid: {', '.join(valid)}")
    return value


def _env_transforms(container) -> list[Transform]:
    """The transforms in a transform's `container`: a Compose (the transforms in it), or
    a TransformedEnv (its transform); those inside a Compose included."""
    found = []
    todo = [container.transform if isinstance(container, TransformedEnv) else container]
    while todo:
        transform = todo.pop()
        if isinstance(transform, Compose):
            todo += list(transform.transforms)
        elif isinstance(transform, Transform):
            found.append(transform)
    return found


class ControllerTransform(Transform):
    """Base class: turns a policy action into joint torques over `substeps` substeps.

    Args:
        action_dim: numbers in one action.
        bound: the action spec is the box [-bound, bound] (policy units); a scalar or
            one value per action dimension.
        needs: the model quantities `control` uses: any of "mass_matrix", "bias",
            "gravity", "jacobian" (the last also gives the tool-site pose).
        mass_scale: multiplies link and tool masses and inertias of the controller's
            own model (1.0: the simulated robot).
        model_tool_mass_kg: the tool's mass (kg) in the controller's own model, spread
            uniformly over the tool's geoms (`robot.uniform_tool`); None: the simulated
            tool. It changes the model's H, C + G and G only: gains from subtree masses
            keep the simulated tool's, as the released controllers took them from the
            simulation's model.
        substeps: 100 Hz substeps per policy action (10: a 10 Hz policy).
        inverse_dynamics_form: how `inverse_dynamics` inverts the dynamics: "discrete"
            (H + dt D) qdd + C + G + D qdot, exact for MuJoCo's Euler step with its
            implicit joint damping D; or "continuous" H qdd + C + G + D qdot, the
            released code's `mj_inverse` (it gives joint 7 about 27% of qdd).
        compensation: what a model-based law cancels besides the inertia (the term
            D_c qdot of `inverse_dynamics`): "full" C + G + D qdot, the joint damping D
            included (released); or "rigid_body" C + G, the damping left to act on the
            arm (passive), so that no world damping below the model's and no actuator
            gain above 1 leaves it with negative damping (docs/design.md, "What the
            controllers compensate").

    Attribute `reuse_simulation` (default True): read the model quantities from the
    simulation's worlds where the controller's model is the simulated robot; False
    computes them from the controller's own model there too (the reference the
    shortcut is tested against). Attribute `fuse_substeps` (default True): there, each
    substep's torque is one compiled call (`fused_torque`) where the controller has one
    (the last one's is handed to the base env's step, which applies it); False calls
    `current_state`, `control` and the base env's `substep` in turn (the same numbers;
    the reference the benchmark compares against).
    """

    reuse_simulation = True
    fuse_substeps = True

    # a keyword renamed -> its name now: `make_env` refuses the old name, naming the new
    renamed_settings: ClassVar[dict[str, str]] = {}

    def __init__(
        self,
        *,
        action_dim: int,
        bound: float | np.ndarray,
        needs: frozenset[str],
        mass_scale: float = 1.0,
        model_tool_mass_kg: float | None = None,
        substeps: int = 10,
        inverse_dynamics_form: str = "discrete",
        compensation: str = "full",
    ) -> None:
        super().__init__(in_keys_inv=["action"], out_keys_inv=["action"])
        self.action_dim = action_dim
        self.needs = frozenset(needs)
        if not isinstance(substeps, int) or substeps < 1:
            raise InputError(f"substeps must be a positive integer, got {substeps!r}")
        if not mass_scale > 0:
            raise InputError(f"mass_scale must be positive, got {mass_scale}")
        if model_tool_mass_kg is not None and not model_tool_mass_kg > 0:
            raise InputError(f"model_tool_mass_kg must be positive, got {model_tool_mass_kg}")
        try:
            bound = np.broadcast_to(np.asarray(bound, dtype=np.float64), (self.action_dim,))
        except (TypeError, ValueError):  # not numbers, or not 1 or action_dim of them
            raise InputError(
                f"bound must be one number or {self.action_dim} numbers, got {bound!r}"
            ) from None
        if not (np.isfinite(bound).all() and (bound > 0).all()):
            raise InputError(f"bound must be positive and finite, got {bound}")
        self.inverse_dynamics_form = checked_choice(
            "inverse_dynamics_form", inverse_dynamics_form, INVERSE_DYNAMICS_FORMS
        )
        self.compensation = checked_choice("compensation", compensation, COMPENSATIONS)
        self.bound = bound.copy()
        self.mass_scale = float(mass_scale)
        self.model_tool_mass_kg = None if model_tool_mass_kg is None else float(model_tool_mass_kg)
        self.substeps = substeps
        self.model: mujoco.MjModel | None = None

    # --- what each controller defines ------------------------------------------------
    def setpoint(self, action: np.ndarray, state: RobotState) -> tuple[np.ndarray, ...]:
        """Setpoint held over the substeps, from the action and the state at t_k."""
        raise NotImplementedError

    def control(self, setpoint: tuple[np.ndarray, ...], state: RobotState) -> np.ndarray:
        """Joint torque (N m, (N, 7)) from the held setpoint and the current state."""
        raise NotImplementedError

    def fused_torque(
        self, setpoint: tuple[np.ndarray, ...], arrays: KernelArrays, torque: tuple
    ) -> bool:
        """One compiled call for a substep's `current_state`, `control` and the base
        env's `apply_torque` (its `torque_arrays`), where `fused` says the controller has
        one: the same operations in the same order, so the same torque. Returns whether
        any world is finished."""
        raise NotImplementedError

    @property
    def fused(self) -> bool:
        """Whether the controller has a `fused_torque` of its own law: one defined by the
        class that defines its `control` (a subclass that changes the law alone keeps the
        chain of calls instead of its parent's kernel)."""

        def owner(name: str) -> type:
            return next(k for k in type(self).__mro__ if name in k.__dict__)

        kernel = owner("fused_torque")
        return kernel is not ControllerTransform and kernel is owner("control")

    def configure_for_task(self, env: ArmTaskEnv) -> None:
        """Take task-dependent defaults (scales, frames) from the base env."""

    def on_bind(self) -> None:
        """Derive model-dependent quantities (gains from subtree masses) after `bind`."""

    # --- the robot model -------------------------------------------------------------
    def bind(
        self,
        tool: str,
        *,
        gravity: bool,
        num_envs: int,
        timestep_s: float = SUBSTEP_DT_S,
        threads: int = 1,
    ) -> None:
        """Build the controller's own arm + tool model for `num_envs` worlds.

        `timestep_s` is the physics step the inverse dynamics inverts; `threads` compute
        the model quantities (0: one per core; one is fastest at these batch sizes).
        """
        self.model = robot_model(
            tool, gravity=gravity, timestep_s=timestep_s, mass_scale=self.mass_scale,
            tool_mass_kg=self.model_tool_mass_kg,
        )  # fmt: skip
        self.batch = mujoco.batch.Batch(self.model, num_envs, nthread=threads)
        self.num_envs = num_envs
        self.gravity_on = bool(gravity)
        self.site_id = self.model.site(TOOL_SITES[tool]).id
        hinges = self.model.jnt_type == int(mujoco.mjtJoint.mjJNT_HINGE)
        if self.model.nv != NUM_JOINTS or not hinges.all():
            raise ValueError("the controller's model must be the arm's 7 hinge joints")
        # the state rows, and the outputs each call copies out (bound before any call)
        self._qpos, self._qvel = self.batch.bind("qpos"), self.batch.bind("qvel")
        self._own = ModelQuantities(
            self.batch, self.model, site_id=self.site_id, num_bodies=self.model.nbody,
            needs=self.needs,
        )  # fmt: skip
        self._simulation: ModelQuantities | None = None
        gains_model = self.model  # the gains' subtree masses: the simulated tool's
        if self.model_tool_mass_kg is not None:
            gains_model = robot_model(
                tool, gravity=gravity, timestep_s=timestep_s, mass_scale=self.mass_scale
            )
        self.subtree_mass = subtree_mass(gains_model)
        self.damping = self.model.dof_damping.copy()
        self.timestep_s = timestep_s
        # the implicit damping's share of the step, added to H by the discrete inverse
        discrete = self.inverse_dynamics_form == "discrete"
        self.dt_damping = timestep_s * self.damping if discrete else np.zeros(NUM_JOINTS)
        # the damping the law cancels, D_c qdot: the model's D, or none (left passive)
        full = self.compensation == "full"
        self.cancelled_damping = self.damping if full else np.zeros(NUM_JOINTS)
        self.torque_limit_nm = TORQUE_LIMIT_NM.copy()
        self.on_bind()

    def robot_state(self, q: np.ndarray, qdot: np.ndarray) -> RobotState:
        """Model quantities at (q, qdot) for every env from the controller's own model,
        as `needs` asks: one batched forward pass (positions, and velocities for C + G).

        J from the joint axes a_k and anchors p_k of the arm's hinge chain at the site
        position x: linear column a_k x (x - p_k), angular column a_k (as mj_jacSite);
        G from the rest configuration's RNE (`gravity_torque`).
        """
        n = q.shape[0]
        if n > self.num_envs:
            raise ValueError(f"robot_state got {n} states for {self.num_envs} envs")
        ids = None if n == self.num_envs else np.arange(n)
        self._qpos[:n] = q
        if "bias" in self.needs:
            self._qvel[:n] = qdot
            self.batch.forward(ids=ids, stage=_STAGE_VEL)
        elif self.needs & {"mass_matrix", "jacobian"} or (
            "gravity" in self.needs and self.gravity_on
        ):
            self.batch.forward(ids=ids, stage=_STAGE_POS)
        return self._own.state(q, qdot)

    def current_state(self, base: ArmTaskEnv) -> RobotState:
        """Model quantities at the base env's current state: read from its worlds where
        the controller's model is the simulated robot (`reuse_simulation`), else
        `robot_state`."""
        q, qdot = base.qpos[:, :NUM_JOINTS], base.qvel[:, :NUM_JOINTS]
        if self._simulation is not None and self.reuse_simulation:
            return self._simulation.state(q, qdot)
        return self.robot_state(q, qdot)

    def discrete_mass_matrix(self, state: RobotState) -> np.ndarray:
        """H + dt D (kg m^2): the inertia an Euler step sees, its joint damping D implicit
        (`kernels.discrete_inertia`)."""
        Hd = np.empty_like(state.H)
        discrete_inertia(state.H, self.dt_damping, Hd)
        return Hd

    def inverse_dynamics(self, state: RobotState, qdd: np.ndarray) -> np.ndarray:
        """ID(qdd) = (H + dt D) qdd + C + G + D_c qdot (N m): with D_c = D
        (`compensation="full"`) the torque that produces joint acceleration qdd over the
        next Euler step, whose joint damping D is implicit; with D_c = 0 ("rigid_body")
        the damping acts too and the step gives qdd - (H + dt D)^-1 D qdot
        (`inverse_dynamics_form="continuous"`: H in place of H + dt D)."""
        u = np.empty_like(qdd)
        inverse_dynamics_torque(
            state.H, self.dt_damping, qdd, state.bias, self.cancelled_damping, state.qdot, u
        )
        return u

    def torque(
        self, setpoint: tuple[np.ndarray, ...], q: np.ndarray, qdot: np.ndarray
    ) -> np.ndarray:
        """Clipped joint torque (N m) at (q, qdot) for the held setpoint."""
        return self._clipped(self.control(setpoint, self.robot_state(q, qdot)))

    def _clipped(self, u: np.ndarray) -> np.ndarray:
        return np.clip(u, -self.torque_limit_nm, self.torque_limit_nm)

    def setpoint_from(self, action: np.ndarray, q: np.ndarray, qdot: np.ndarray):
        """Setpoint from a policy action (N, action_dim), clipped to the bound (PPO's
        Gaussian samples may exceed it), and the state (q, qdot) at t_k."""
        return self._setpoint_and_state(action, q, qdot)[0]

    def _setpoint_and_state(
        self, action: np.ndarray, q: np.ndarray, qdot: np.ndarray, state: RobotState | None = None
    ) -> tuple[tuple[np.ndarray, ...], RobotState]:
        action = np.asarray(action, dtype=np.float64)
        expected = (q.shape[0], self.action_dim)
        if action.shape != expected:
            raise ValueError(
                f"{type(self).__name__} action must have shape {expected}, "
                f"got {tuple(action.shape)}"
            )
        check_finite(action, f"{type(self).__name__} action")
        action = np.clip(action, -self.bound, self.bound)
        state = self.robot_state(q, qdot) if state is None else state
        return self.setpoint(action, state), state

    # --- TorchRL plumbing -------------------------------------------------------------
    def set_container(self, container) -> None:
        super().set_container(container)
        others = [
            other
            for other in _env_transforms(container)
            if isinstance(other, ControllerTransform) and other is not self
        ]
        if others:
            names = " and ".join(type(t).__name__ for t in (*others, self))
            raise InputError(
                f"an env takes one controller, got {names}: a controller turns the "
                "policy's action into joint torques, so a second would take the first's "
                "torques for its actions; stack other transforms, not controllers"
            )
        base = getattr(container, "base_env", None)
        if isinstance(base, ArmTaskEnv):
            self._bind_to(base)

    def _bind_to(self, base: ArmTaskEnv) -> None:
        self.configure_for_task(base)
        self.bind(
            base.tool,
            gravity=base.gravity,
            num_envs=base.num_envs,
            timestep_s=base.model.opt.timestep,
            threads=1,
        )
        self.torque_limit_nm = base.torque_limit_nm.copy()
        self._simulation = (
            ModelQuantities(
                base.batch, base.model, site_id=base.model.site(TOOL_SITES[base.tool]).id,
                num_bodies=self.model.nbody, needs=self.needs,
            )
            if simulation_matches(base.model, self.model)
            else None
        )  # fmt: skip
        self._kernel_arrays = (
            self._simulation.kernel_arrays(base.qpos, base.qvel)
            if self._simulation is not None and self.fused
            else None
        )
        self._bound_env = base

    def _base_env(self) -> ArmTaskEnv:
        base = getattr(self.container, "base_env", None)
        if not isinstance(base, ArmTaskEnv):
            raise TypeError(f"{type(self).__name__} needs an ArmTaskEnv as its base env")
        if getattr(self, "_bound_env", None) is not base:
            self._bind_to(base)
        return base

    def run_substeps(self, base: ArmTaskEnv, action: np.ndarray) -> np.ndarray:
        """One policy step on the base env's raw arrays: the setpoint from `action` and
        the state now, the first `substeps - 1` substeps run; returns the torque of the
        last substep, which the caller applies."""
        q, qdot = base.qpos[:, :NUM_JOINTS], base.qvel[:, :NUM_JOINTS]
        state = self.current_state(base)  # at t_k
        setpoint, state = self._setpoint_and_state(action, q, qdot, state)
        arrays = self._kernel_arrays if self.reuse_simulation and self.fuse_substeps else None
        if arrays is None:
            for _ in range(self.substeps - 1):  # the base env clips to the torque limits
                base.substep(self.control(setpoint, state))
                state = self.current_state(base)
        else:  # the same, one compiled call per substep, the last one's u returned
            torque = base.torque_arrays()
            for _ in range(self.substeps - 1):
                base.advance(self.fused_torque(setpoint, arrays, torque))
            self.fused_torque(setpoint, arrays, torque)  # its ctrl is set again by the caller
            return self._clipped(arrays.u)  # a new array
        return self._clipped(self.control(setpoint, state))

    def inv(self, tensordict: TensorDictBase) -> TensorDictBase:
        """A shallow copy of `tensordict` whose action is the last substep's torque (as
        `Transform.inv`, without its keyword-argument dispatch)."""
        return self._inv_call(tensordict.clone(recurse=False))

    def _inv_call(self, tensordict: TensorDictBase) -> TensorDictBase:
        base = self._base_env()
        action = tensordict.get("action")
        check_float(action, f"{type(self).__name__} action")
        torque = self.run_substeps(base, action.detach().cpu().numpy())
        torque = torch.from_numpy(torque.astype(np.float32))
        tensordict.set("action", torque if base.device.type == "cpu" else torque.to(base.device))
        return tensordict

    def transform_action_spec(self, action_spec: TensorSpec) -> TensorSpec:
        if isinstance(action_spec, Composite):
            action_spec = action_spec.clone()
            action_spec["action"] = self.transform_action_spec(action_spec["action"])
            return action_spec
        shape = (*action_spec.shape[:-1], self.action_dim)
        high = torch.as_tensor(self.bound, dtype=torch.float32).expand(shape)
        return Bounded(
            low=-high.clone(),
            high=high.clone(),
            shape=shape,
            dtype=torch.float32,
            device=action_spec.device,
        )

    def forward(self, tensordict: TensorDictBase) -> TensorDictBase:
        raise RuntimeError(f"{type(self).__name__} only works inside a TransformedEnv")


FRAMES = ("world", "tool")
STIFFNESS = (2.0, 2.0, 2.0, 6.0, 6.0, 6.0)  # the paper's task-space K (s^-2)


def critical_damping(stiffness: float | np.ndarray) -> float | np.ndarray:
    """B = 2 sqrt(K) (s^-1): e'' = -K e - B e' is critically damped."""
    return 2 * np.sqrt(stiffness)


def six(values: float | np.ndarray) -> np.ndarray:
    """One number per task-space axis: `values` broadcast to 6 floats (a copy)."""
    return np.broadcast_to(np.asarray(values, dtype=float), (6,)).copy()


def task_gains(stiffness: float | np.ndarray, damping: float | np.ndarray | None):
    """(K (s^-2), B (s^-1)), 6 each: B = `critical_damping`(K) unless given."""
    K = six(stiffness)
    return K, critical_damping(K) if damping is None else six(damping)


def positive(name: str, value: float) -> float:
    """`value` as a float; InputError unless it is > 0."""
    if not value > 0:
        raise InputError(f"{name} must be positive, got {value}")
    return float(value)


class JointSetpointController(ControllerTransform):
    """Shared by joint PD and inverse dynamics: a joint position (and velocity) setpoint.

        q_des = q(t_k) + s a[0:7],   qd_des = 0, or s_v a[7:14] with velocity setpoints

    Args:
        scale_rad: s, joint setpoint change per unit action (rad).
        bound: action bound (policy units), one value or one per action number.
        velocity_setpoints: the action also carries qd_des (14 numbers instead of 7).
        velocity_scale_rad_s: s_v, qd_des per unit action (rad/s); default s per 1 s.
        needs, mass_scale, model_tool_mass_kg, substeps, inverse_dynamics_form,
            compensation: as for `ControllerTransform`.
    """

    def __init__(
        self,
        *,
        scale_rad: float,
        bound: float | np.ndarray,
        velocity_setpoints: bool,
        velocity_scale_rad_s: float | None,
        needs: frozenset[str],
        mass_scale: float,
        model_tool_mass_kg: float | None,
        substeps: int,
        inverse_dynamics_form: str = "discrete",
        compensation: str = "full",
    ) -> None:
        dim = NUM_JOINTS * (2 if velocity_setpoints else 1)
        bound = np.asarray(bound, dtype=np.float64)
        if bound.shape == (NUM_JOINTS,) and velocity_setpoints:
            bound = np.tile(bound, 2)
        super().__init__(
            action_dim=dim,
            bound=bound,
            needs=needs,
            mass_scale=mass_scale,
            model_tool_mass_kg=model_tool_mass_kg,
            substeps=substeps,
            inverse_dynamics_form=inverse_dynamics_form,
            compensation=compensation,
        )
        self.scale_rad = float(scale_rad)
        self.velocity_setpoints = velocity_setpoints
        self.velocity_scale_rad_s = (
            self.scale_rad if velocity_scale_rad_s is None else float(velocity_scale_rad_s)
        )

    def setpoint(self, action: np.ndarray, state: RobotState) -> tuple[np.ndarray, ...]:
        q_des = state.q + self.scale_rad * action[:, :NUM_JOINTS]
        if self.velocity_setpoints:
            qd_des = self.velocity_scale_rad_s * action[:, NUM_JOINTS:]
        else:
            qd_des = np.zeros_like(q_des)
        return q_des, qd_des


class PoseSetpointController(ControllerTransform):
    """Shared by the task-space controllers: a tool-site pose (and velocity) setpoint,
    and the settings every one of them takes (a subclass adds its law's own and passes
    these on as `**pose`).

        x_des = x(t_k) + s_p a[0:3]          (world frame; "tool": R(t_k) s_p a[0:3])
        R_des = Exp(s_r a[3:6]) R(t_k)
        xd_des = 0                           (or (s_p a[6:9], s_r a[9:12]) per second)

    The pose part of the action comes first (`pose_dim` numbers: 6, or 12 with velocity
    setpoints); a subclass may append `extra_dim` numbers of its own, each in [-1, 1].
    Every law reads H, C + G and the site's Jacobian and pose.

    Args:
        position_scale_m: s_p (m per unit action); default the task's (0.3 peg
            insertion, 0.9 otherwise).
        rotation_scale_rad: s_r (rad per unit action); default the task's (0.1 peg
            insertion, 0.3 otherwise).
        position_frame: "world" or "tool" (the site frame at t_k); default the task's.
        bound: action bound, policy units (PPO default 1; SAC (1.67 x3, 0.6 x3)): one
            number or one per pose number (the `extra_dim` numbers' bound is then 1), or
            one per action number.
        velocity_setpoints: the action also carries xd_des (12 pose numbers, not 6).
        null_damping_s: B_null (s^-1), the damping of joint motion that leaves the site
            still.
        compensation: "full" (C + G + D qdot, released) or "rigid_body" (C + G, the
            joint damping left to act), as for `ControllerTransform`.
        mass_scale, model_tool_mass_kg, substeps: as for `ControllerTransform`.
    """

    extra_dim = 0

    def __init__(
        self,
        *,
        position_scale_m: float | None = None,
        rotation_scale_rad: float | None = None,
        position_frame: str | None = None,
        bound: float | np.ndarray = 1.0,
        velocity_setpoints: bool = False,
        null_damping_s: float = 1.0,
        compensation: str = "full",
        mass_scale: float = 1.0,
        model_tool_mass_kg: float | None = None,
        substeps: int = 10,
    ) -> None:
        self.pose_dim = 12 if velocity_setpoints else 6
        if self.extra_dim:
            bound = np.asarray(bound, dtype=np.float64)
            if bound.size != self.pose_dim + self.extra_dim:
                pose_bound = np.broadcast_to(bound, (self.pose_dim,))
                bound = np.concatenate([pose_bound, np.ones(self.extra_dim)])
        super().__init__(
            action_dim=self.pose_dim + self.extra_dim,
            bound=bound,
            needs=frozenset({"mass_matrix", "bias", "jacobian"}),
            mass_scale=mass_scale,
            model_tool_mass_kg=model_tool_mass_kg,
            substeps=substeps,
            compensation=compensation,
        )
        if position_frame is not None and position_frame not in FRAMES:
            raise InputError(f"position_frame must be one of {FRAMES}, got {position_frame!r}")
        self._scales = (position_scale_m, rotation_scale_rad, position_frame)
        self.position_scale_m = 0.9 if position_scale_m is None else float(position_scale_m)
        self.rotation_scale_rad = 0.3 if rotation_scale_rad is None else float(rotation_scale_rad)
        self.position_frame = "world" if position_frame is None else position_frame
        self.velocity_setpoints = velocity_setpoints
        self.null_damping_s = float(null_damping_s)

    def pose_torque(
        self,
        law: Callable,
        regularisation: float,
        state: RobotState,
        pose: tuple[np.ndarray, np.ndarray, np.ndarray],
        K: np.ndarray,
        B: np.ndarray,
    ) -> np.ndarray:
        """u (N m, (N, 7)) of a task-space law kernel (`impedance_law`, `osc_law`) at
        `state` for the pose setpoint (x_des, R_des, xd_des), with per-env gains K (s^-2)
        and B (s^-1), each (N, 6), and the law's `regularisation` (J+'s damping, or
        Lambda's lambda)."""
        u = np.empty_like(state.qdot)
        law(
            pose, K, B, regularisation, self.null_damping_s, self.dt_damping,
            self.cancelled_damping, state.H, state.bias, state.J, state.x, state.R,
            state.qdot, u,
        )  # fmt: skip
        return u

    def configure_for_task(self, env: ArmTaskEnv) -> None:
        position, rotation, frame = self._scales
        task_position, task_rotation, task_frame = env.impedance_scales
        self.position_scale_m = task_position if position is None else position
        self.rotation_scale_rad = task_rotation if rotation is None else rotation
        self.position_frame = task_frame if frame is None else frame

    def pose_setpoint(
        self, action: np.ndarray, state: RobotState
    ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """(x_des (N, 3), R_des (N, 3, 3), xd_des (N, 6)) from the pose part of `action`."""
        delta = self.position_scale_m * action[:, 0:3]
        if self.position_frame == "tool":
            delta = np.einsum("nij,nj->ni", state.R, delta)
        x_des = state.x + delta
        R_des = rotvec_to_mat(self.rotation_scale_rad * action[:, 3:6]) @ state.R
        if self.velocity_setpoints:
            xd_des = np.concatenate(
                [self.position_scale_m * action[:, 6:9], self.rotation_scale_rad * action[:, 9:12]],
                axis=1,
            )
        else:
            xd_des = np.zeros((action.shape[0], 6))
        return x_des, R_des, xd_des

    def setpoint(self, action: np.ndarray, state: RobotState) -> tuple[np.ndarray, ...]:
        return self.pose_setpoint(action, state)
