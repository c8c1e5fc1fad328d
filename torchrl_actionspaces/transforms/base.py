"""What the controllers share: the robot model, the substep loop, the action spec.

A controller is a TorchRL `Transform` placed closest to the base env. One policy
action at time t_k becomes a setpoint, computed once from the action and the state at
t_k; then, for each of the `substeps` 100 Hz substeps, a torque recomputed from the
current state (closed loop, zero-order hold on the setpoint):

    setpoint = setpoint(action, state(t_k))
    for each substep: u = clip(control(setpoint, state), -torque_limit, torque_limit)

The controller owns an MjModel of the arm and tool only (no scene, no contacts, the
task's gravity flag), from which it computes H(q), C(q, qdot) + G(q), G(q), the tool-site
Jacobian J and pose for every env in one batched MuJoCo call (`mujoco.batch`): it is a
pure function of state and setpoint, and `mass_scale` makes the controller's model
differ from the simulated robot. Where the controller's model is the simulated robot
(`simulation_matches`: mass_scale 1, the same arm and tool, nothing attached to them),
it reads these quantities from the simulation's worlds instead, which their step has
already computed at the new state: the same numbers (the arm's block of the scene's
mass matrix and bias equals the arm model's bit for bit; tests/test_model_source.py)
without a second forward pass.

The substeps run on the base env's raw arrays (`ArmTaskEnv.substep`): the inverse
transform runs the first `substeps - 1` and hands the base env the torque of the last,
so a policy step costs one TensorDict round trip. Where the controller reads the
simulation's quantities, each of those substeps is one compiled call of the controller
(`fused_torque`: the quantities, its law and the torque clip) and one of the base env
(`ArmTaskEnv.advance`: the physics, the divergence check, the reward); the last
substep's torque is that call's too.
"""

from __future__ import annotations

from dataclasses import dataclass

import mujoco
import mujoco.batch
import numba
import numpy as np
import torch
from tensordict import TensorDictBase
from torchrl.data import Bounded, Composite, TensorSpec
from torchrl.envs import Compose, Transform, TransformedEnv

from torchrl_actionspaces.envs.base import SUBSTEP_DT_S, ArmTaskEnv, check_finite, check_float
from torchrl_actionspaces.errors import InputError
from torchrl_actionspaces.robot import (
    NUM_JOINTS,
    TOOL_SITES,
    TORQUE_LIMIT_NM,
    robot_model,
    subtree_mass,
)
from torchrl_actionspaces.rotations import rotvec_to_mat

FRAMES = ("world", "tool")
_STAGE_POS = int(mujoco.mjtStage.mjSTAGE_POS)
_STAGE_VEL = int(mujoco.mjtStage.mjSTAGE_VEL)
INVERSE_DYNAMICS_FORMS = ("discrete", "continuous")


@dataclass
class RobotState:
    """Measured state and the model quantities computed from it, batched over envs.

    q (rad), qdot (rad/s): (N, 7). H: mass matrix (N, 7, 7), kg m^2. bias: C + G (N, 7),
    N m. gravity: G (N, 7), N m. J: tool-site Jacobian (N, 6, 7), rows (linear, angular).
    x: tool-site position (N, 3), m. R: tool-site orientation (N, 3, 3).
    """

    q: np.ndarray
    qdot: np.ndarray
    H: np.ndarray | None = None
    bias: np.ndarray | None = None
    gravity: np.ndarray | None = None
    J: np.ndarray | None = None
    x: np.ndarray | None = None
    R: np.ndarray | None = None


@numba.njit(cache=True)
def gravity_torque(
    cinert: np.ndarray,
    cdof: np.ndarray,
    parent: np.ndarray,
    dof_body: np.ndarray,
    gravity: np.ndarray,
    G: np.ndarray,
) -> None:
    """G (N, k), N m, of the first k dofs: MuJoCo's RNE (mj_rne) at qdot = 0, in its order.

    At rest every body's spatial acceleration is -g, so f_b = I_b (0, -g) (com-based
    inertia I_b = cinert of bodies 1..B-1), f summed from each body into its parent,
    G_j = cdof_j . f_body(j); sums ordered as mj_rne's and mju_dot's, so G equals the
    bias of a forward pass at qdot = 0 bit for bit.
    """
    num_bodies = cinert.shape[1]
    f = np.zeros((num_bodies, 6))
    v3, v4, v5 = -gravity[0], -gravity[1], -gravity[2]
    for n in range(cinert.shape[0]):
        for b in range(1, num_bodies):
            i = cinert[n, b]
            f[b, 0] = i[0] * 0.0 + i[3] * 0.0 + i[4] * 0.0 - i[8] * v4 + i[7] * v5
            f[b, 1] = i[3] * 0.0 + i[1] * 0.0 + i[5] * 0.0 + i[8] * v3 - i[6] * v5
            f[b, 2] = i[4] * 0.0 + i[5] * 0.0 + i[2] * 0.0 - i[7] * v3 + i[6] * v4
            f[b, 3] = i[8] * 0.0 - i[7] * 0.0 + i[9] * v3
            f[b, 4] = i[6] * 0.0 - i[8] * 0.0 + i[9] * v4
            f[b, 5] = i[7] * 0.0 - i[6] * 0.0 + i[9] * v5
        for b in range(num_bodies - 1, 0, -1):
            if parent[b]:
                for r in range(6):
                    f[parent[b], r] += f[b, r]
        for j in range(G.shape[1]):  # mju_dot of 6: two interleaved pairs, then the tail
            c, fb = cdof[n, j], f[dof_body[j]]
            total = (c[0] * fb[0] + c[2] * fb[2]) + (c[1] * fb[1] + c[3] * fb[3])
            total += c[4] * fb[4]
            G[n, j] = total + c[5] * fb[5]


@numba.njit(cache=True)
def gather_quantities(
    M: np.ndarray,
    dense_index: np.ndarray,
    qfrc_bias: np.ndarray,
    xaxis: np.ndarray,
    xanchor: np.ndarray,
    site_xpos: np.ndarray,
    site_xmat: np.ndarray,
    site: int,
    H: np.ndarray,
    bias: np.ndarray,
    J: np.ndarray,
    x: np.ndarray,
    R: np.ndarray,
) -> None:
    """Copy out of a batch's fields, for the n = H.shape[0] (or J's) first worlds: the
    dense arm block H[i, j] = M[index[i, j]] (kg m^2), the arm's C + G (N m), the site
    pose (x, R) and its Jacobian J (`hinge_jacobian`); an output of size 0 is skipped."""
    for n in range(H.shape[0]):
        for i in range(H.shape[1]):
            for j in range(H.shape[2]):
                H[n, i, j] = M[n, dense_index[i, j]]
    for n in range(bias.shape[0]):
        for i in range(bias.shape[1]):
            bias[n, i] = qfrc_bias[n, i]
    for n in range(x.shape[0]):
        for r in range(3):
            x[n, r] = site_xpos[n, site, r]
            for c in range(3):
                R[n, r, c] = site_xmat[n, site, 3 * r + c]
    if J.shape[0]:
        hinge_jacobian(xaxis, xanchor, x, J)


@numba.njit(cache=True)
def inverse_dynamics_torque(
    H: np.ndarray,
    dt_damping: np.ndarray,
    qdd: np.ndarray,
    bias: np.ndarray,
    damping: np.ndarray,
    qdot: np.ndarray,
    u: np.ndarray,
) -> None:
    """u = (H + dt D) qdd + (C + G) + D qdot (N m) per env, D the diagonal joint damping
    (N m s/rad) and dt_damping the diagonal of dt D (zeros: the continuous-time form)."""
    for n in range(H.shape[0]):
        for i in range(H.shape[1]):
            total = 0.0
            for j in range(H.shape[2]):
                h = H[n, i, j] + dt_damping[i] if i == j else H[n, i, j] + 0.0
                total += h * qdd[n, j]
            u[n, i] = total + bias[n, i] + damping[i] * qdot[n, i]


@numba.njit(cache=True)
def hinge_jacobian(axis: np.ndarray, anchor: np.ndarray, x: np.ndarray, J: np.ndarray) -> None:
    """J (N, 6, k) of point x (N, 3) on a chain of k hinges with world axes a and anchors
    p (N, k, 3): linear column a x (x - p), angular column a (as mj_jacSite)."""
    for n in range(J.shape[0]):
        for k in range(J.shape[2]):
            a, p = axis[n, k], anchor[n, k]
            lx, ly, lz = x[n, 0] - p[0], x[n, 1] - p[1], x[n, 2] - p[2]
            J[n, 0, k] = a[1] * lz - a[2] * ly
            J[n, 1, k] = a[2] * lx - a[0] * lz
            J[n, 2, k] = a[0] * ly - a[1] * lx
            J[n, 3, k], J[n, 4, k], J[n, 5, k] = a[0], a[1], a[2]


# stand-ins for the fields a controller does not need (of no world)
_NO_ROWS, _NO_X = np.empty((0, 0)), np.empty((0, 3))
_NO_SITES, _NO_H, _NO_J = np.empty((0, 0, 9)), np.empty((0, 3, 3)), np.empty((0, 6, 7))


@numba.njit(cache=True)
def read_quantities(model: tuple, gravity_model: tuple, outputs: tuple) -> None:
    """`ModelQuantities.state` in one compiled call, into preallocated outputs (H, bias,
    J, x, R, G), each of size 0 where not needed: `gather_quantities` of `model`, then
    G by `gravity_torque` of `gravity_model` where it is not empty."""
    H, bias, J, x, R, G = outputs
    gather_quantities(*model, H, bias, J, x, R)
    if G.shape[0] and gravity_model[0].shape[0]:
        gravity_torque(*gravity_model, G)


@dataclass
class KernelArrays:
    """What a controller's fused substep kernel reads and writes, all live or
    preallocated for the env's worlds: `model` and `gravity_model` (the simulation's
    bound fields and indices, in `gather_quantities`'s and `gravity_torque`'s order),
    `outputs` (H, bias, J, x, R, G), the arm's q and qdot (views of the worlds' qpos and
    qvel), and the torque u (N, 7)."""

    model: tuple
    gravity_model: tuple
    outputs: tuple
    q: np.ndarray
    qdot: np.ndarray
    u: np.ndarray


class ModelQuantities:
    """Reads H, C + G, G, J and the tool-site pose of N worlds from a `mujoco.batch.Batch`
    whose first 7 dofs, joints and bodies after the world are the arm and tool (the
    controller's own model, or the simulation's worlds where they are the same robot).

    Binds only the fields `needs` asks for (a bound field is copied out after every
    call of the batch).
    """

    def __init__(
        self,
        batch: mujoco.batch.Batch,
        model: mujoco.MjModel,
        *,
        site_id: int,
        num_bodies: int,
        needs: frozenset[str],
    ) -> None:
        self.needs = needs
        self.site_id = site_id
        self.gravity_on = bool(np.any(model.opt.gravity))
        self.gravity = model.opt.gravity.copy()
        fields = {"mass_matrix": ("M",), "bias": ("qfrc_bias",)}
        fields["jacobian"] = ("site_xpos", "site_xmat", "xaxis", "xanchor")
        fields["gravity"] = ("cinert", "cdof") if self.gravity_on else ()
        self.arrays = {name: batch.bind(name) for need in needs for name in fields[need]}
        # dense H[i, j] = M[index[i, j]]: M holds the lower triangle by rows (CSR)
        self.dense_index = np.empty((NUM_JOINTS, NUM_JOINTS), dtype=np.int64)
        for i in range(NUM_JOINTS):
            for k in range(model.M_rowadr[i], model.M_rowadr[i] + model.M_rownnz[i]):
                j = model.M_colind[k]
                self.dense_index[i, j] = self.dense_index[j, i] = k
        self.parent = model.body_parentid[:num_bodies].copy()
        self.dof_body = model.dof_bodyid[:NUM_JOINTS].copy()
        self.num_bodies = num_bodies
        a = self.arrays
        self.model = (
            a.get("M", _NO_ROWS), self.dense_index, a.get("qfrc_bias", _NO_ROWS),
            a.get("xaxis", _NO_SITES), a.get("xanchor", _NO_SITES),
            a.get("site_xpos", _NO_SITES), a.get("site_xmat", _NO_SITES), site_id,
        )  # fmt: skip

    def state(self, q: np.ndarray, qdot: np.ndarray) -> RobotState:
        """The quantities of the first n = len(q) worlds, whose state is (q, qdot)."""
        n = q.shape[0]
        state = RobotState(q=q.copy(), qdot=qdot.copy())
        a, needs = self.arrays, self.needs
        if needs & {"mass_matrix", "bias", "jacobian"}:
            H = np.empty((n, NUM_JOINTS, NUM_JOINTS)) if "mass_matrix" in needs else None
            bias = np.empty((n, NUM_JOINTS)) if "bias" in needs else None
            if "jacobian" in needs:
                state.x, state.R, state.J = (
                    np.empty((n, 3)),
                    np.empty((n, 3, 3)),
                    np.empty((n, 6, NUM_JOINTS)),
                )
            gather_quantities(
                *self.model,
                _NO_H if H is None else H, _NO_ROWS if bias is None else bias,
                _NO_J if state.J is None else state.J, _NO_X if state.x is None else state.x,
                _NO_H if state.R is None else state.R,
            )  # fmt: skip
            state.H, state.bias = H, bias
        if "gravity" in needs:
            state.gravity = np.zeros((n, NUM_JOINTS))
            if self.gravity_on:
                gravity_torque(
                    a["cinert"][:n, : self.num_bodies], a["cdof"][:n, :NUM_JOINTS],
                    self.parent, self.dof_body, self.gravity, state.gravity,
                )  # fmt: skip
        return state

    def kernel_arrays(self, qpos: np.ndarray, qvel: np.ndarray) -> KernelArrays:
        """Preallocated outputs for all the batch's worlds, whose live qpos and qvel
        these are, with this batch's fields (a fused kernel's `read_quantities`)."""
        n, needs = qpos.shape[0], self.needs
        gravity_model: tuple = (np.empty((0, 0, 10)), np.empty((0, 0, 6)))
        if "gravity" in needs and self.gravity_on:
            gravity_model = (
                self.arrays["cinert"][:, : self.num_bodies], self.arrays["cdof"][:, :NUM_JOINTS],
            )  # fmt: skip
        gravity_model += (self.parent, self.dof_body, self.gravity)
        jacobian = "jacobian" in needs
        outputs = (
            np.empty((n, NUM_JOINTS, NUM_JOINTS)) if "mass_matrix" in needs else _NO_H,
            np.empty((n, NUM_JOINTS)) if "bias" in needs else _NO_ROWS,
            np.empty((n, 6, NUM_JOINTS)) if jacobian else _NO_J,
            np.empty((n, 3)) if jacobian else _NO_X,
            np.empty((n, 3, 3)) if jacobian else _NO_H,
            np.zeros((n, NUM_JOINTS)) if "gravity" in needs else _NO_ROWS,
        )
        return KernelArrays(
            model=self.model, gravity_model=gravity_model, outputs=outputs,
            q=qpos[:, :NUM_JOINTS], qdot=qvel[:, :NUM_JOINTS], u=np.empty((n, NUM_JOINTS)),
        )  # fmt: skip


def simulation_matches(simulated: mujoco.MjModel, own: mujoco.MjModel) -> bool:
    """Whether the simulation's arm and tool are the controller's model: the same bodies,
    joints, inertias and physics options first, and no other body attached to them.

    Then the arm's block of the simulation's mass matrix and its bias are the controller
    model's: a body hanging off the world (a nail, a block, a hole) is a separate tree,
    and contacts and constraints enter neither.
    """
    bodies, joints = own.nbody, own.njnt
    if simulated.nbody < bodies or simulated.njnt < joints:
        return False
    body_fields = ("body_parentid", "body_pos", "body_quat", "body_ipos", "body_iquat")
    body_fields += ("body_mass", "body_inertia", "body_gravcomp", "body_jntadr")
    joint_fields = ("jnt_type", "jnt_bodyid", "jnt_pos", "jnt_axis")
    dof_fields = ("dof_damping", "dof_armature", "dof_bodyid")
    same = all(np.array_equal(getattr(simulated, f)[:bodies], getattr(own, f)) for f in body_fields)
    same &= all(
        np.array_equal(getattr(simulated, f)[:joints], getattr(own, f)) for f in joint_fields
    )
    same &= all(
        np.array_equal(getattr(simulated, f)[: own.nv], getattr(own, f)) for f in dof_fields
    )
    same &= np.array_equal(simulated.opt.gravity, own.opt.gravity)
    same &= simulated.opt.timestep == own.opt.timestep
    attached = np.isin(simulated.body_parentid[bodies:], np.arange(1, bodies))
    return bool(same and not attached.any())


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
        substeps: 100 Hz substeps per policy action (10: a 10 Hz policy).
        inverse_dynamics_form: how `inverse_dynamics` inverts the dynamics: "discrete"
            (H + dt D) qdd + C + G + D qdot, exact for MuJoCo's Euler step with its
            implicit joint damping D; or "continuous" H qdd + C + G + D qdot, the
            released code's `mj_inverse` (it gives joint 7 about 27% of qdd).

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

    def __init__(
        self,
        *,
        action_dim: int,
        bound: float | np.ndarray,
        needs: frozenset[str],
        mass_scale: float = 1.0,
        substeps: int = 10,
        inverse_dynamics_form: str = "discrete",
    ) -> None:
        super().__init__(in_keys_inv=["action"], out_keys_inv=["action"])
        self.action_dim = action_dim
        self.needs = frozenset(needs)
        if not isinstance(substeps, int) or substeps < 1:
            raise InputError(f"substeps must be a positive integer, got {substeps!r}")
        if not mass_scale > 0:
            raise InputError(f"mass_scale must be positive, got {mass_scale}")
        try:
            bound = np.broadcast_to(np.asarray(bound, dtype=np.float64), (self.action_dim,))
        except (TypeError, ValueError):  # not numbers, or not 1 or action_dim of them
            raise InputError(
                f"bound must be one number or {self.action_dim} numbers, got {bound!r}"
            ) from None
        if not (np.isfinite(bound).all() and (bound > 0).all()):
            raise InputError(f"bound must be positive and finite, got {bound}")
        if inverse_dynamics_form not in INVERSE_DYNAMICS_FORMS:
            raise InputError(
                f"unknown inverse_dynamics_form {inverse_dynamics_form!r}; valid forms: "
                f"{', '.join(INVERSE_DYNAMICS_FORMS)}"
            )
        self.inverse_dynamics_form = inverse_dynamics_form
        self.bound = bound.copy()
        self.mass_scale = float(mass_scale)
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
            tool, gravity=gravity, timestep_s=timestep_s, mass_scale=self.mass_scale
        )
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
        self.subtree_mass = subtree_mass(self.model)
        self.damping = self.model.dof_damping.copy()
        self.timestep_s = timestep_s
        # the implicit damping's share of the step, added to H by the discrete inverse
        discrete = self.inverse_dynamics_form == "discrete"
        self._dt_damping = timestep_s * self.damping if discrete else np.zeros(NUM_JOINTS)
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
        """H + dt D (kg m^2): the inertia an Euler step sees, its joint damping D implicit."""
        return state.H + np.diag(self._dt_damping)

    def inverse_dynamics(self, state: RobotState, qdd: np.ndarray) -> np.ndarray:
        """ID(qdd) = (H + dt D) qdd + C + G + D qdot: the torque that produces joint
        acceleration qdd over the next Euler step, whose joint damping D is implicit
        (`inverse_dynamics_form="continuous"`: H qdd + C + G + D qdot, without dt D)."""
        u = np.empty_like(qdd)
        inverse_dynamics_torque(
            state.H, self._dt_damping, qdd, state.bias, self.damping, state.qdot, u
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


class JointSetpointController(ControllerTransform):
    """Shared by joint PD and inverse dynamics: a joint position (and velocity) setpoint.

        q_des = q(t_k) + s a[0:7],   qd_des = 0, or s_v a[7:14] with velocity setpoints

    Args:
        scale_rad: s, joint setpoint change per unit action (rad).
        bound: action bound (policy units), one value or one per action number.
        velocity_setpoints: the action also carries qd_des (14 numbers instead of 7).
        velocity_scale_rad_s: s_v, qd_des per unit action (rad/s); default s per 1 s.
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
        substeps: int,
        inverse_dynamics_form: str = "discrete",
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
            substeps=substeps,
            inverse_dynamics_form=inverse_dynamics_form,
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
    """Shared by the task-space controllers: a tool-site pose (and velocity) setpoint.

        x_des = x(t_k) + s_p a[0:3]          (world frame; "tool": R(t_k) s_p a[0:3])
        R_des = Exp(s_r a[3:6]) R(t_k)
        xd_des = 0                           (or (s_p a[6:9], s_r a[9:12]) per second)

    The pose part of the action comes first (`pose_dim` numbers: 6, or 12 with velocity
    setpoints); a subclass may append `extra_dim` numbers of its own.

    Args:
        position_scale_m: s_p (m per unit action); default the task's (0.3 peg
            insertion, 0.9 otherwise).
        rotation_scale_rad: s_r (rad per unit action); default the task's (0.1 peg
            insertion, 0.3 otherwise).
        position_frame: "world" or "tool" (the site frame at t_k); default the task's.
        velocity_setpoints: the action also carries xd_des.
    """

    def __init__(
        self,
        *,
        position_scale_m: float | None,
        rotation_scale_rad: float | None,
        position_frame: str | None,
        velocity_setpoints: bool,
        bound: float | np.ndarray,
        needs: frozenset[str],
        mass_scale: float,
        substeps: int,
        extra_dim: int = 0,
        inverse_dynamics_form: str = "discrete",
    ) -> None:
        self.pose_dim = 12 if velocity_setpoints else 6
        super().__init__(
            action_dim=self.pose_dim + extra_dim,
            bound=bound,
            needs=needs,
            mass_scale=mass_scale,
            substeps=substeps,
            inverse_dynamics_form=inverse_dynamics_form,
        )
        if position_frame is not None and position_frame not in FRAMES:
            raise InputError(f"position_frame must be one of {FRAMES}, got {position_frame!r}")
        self._scales = (position_scale_m, rotation_scale_rad, position_frame)
        self.position_scale_m = 0.9 if position_scale_m is None else float(position_scale_m)
        self.rotation_scale_rad = 0.3 if rotation_scale_rad is None else float(rotation_scale_rad)
        self.position_frame = "world" if position_frame is None else position_frame
        self.velocity_setpoints = velocity_setpoints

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
