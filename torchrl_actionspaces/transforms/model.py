"""The controller's model quantities: H(q), C(q, qdot) + G(q), G(q), the tool-site
Jacobian J and pose, batched over envs.

`ModelQuantities` reads them from a `mujoco.batch.Batch` whose first 7 dofs are the arm
and tool: the controller's own model (an MjModel of the arm and tool only, no scene, no
contacts, the task's gravity flag; `mass_scale` and `model_tool_mass_kg` make it
differ from the simulated robot), or the simulation's worlds where they are the same
robot (`simulation_matches`: the same arm and tool, nothing attached to them), which
their step has already computed at the new state: the same numbers (the arm's block of
the scene's mass matrix and bias equals the arm model's bit for bit;
tests/test_model_source.py) without a second forward pass. The numba readers
(`read_quantities`) do the same in one compiled call for the fused substep kernels.
"""

from __future__ import annotations

from dataclasses import dataclass

import mujoco
import mujoco.batch
import numba
import numpy as np

from torchrl_actionspaces.robot.arm import NUM_JOINTS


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


# stand-ins for the fields a controller does not need (of no world): NO_ROWS also for
# a law's G without gravity compensation
NO_ROWS, _NO_X = np.empty((0, 0)), np.empty((0, 3))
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
            a.get("M", NO_ROWS), self.dense_index, a.get("qfrc_bias", NO_ROWS),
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
                _NO_H if H is None else H, NO_ROWS if bias is None else bias,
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
            np.empty((n, NUM_JOINTS)) if "bias" in needs else NO_ROWS,
            np.empty((n, 6, NUM_JOINTS)) if jacobian else _NO_J,
            np.empty((n, 3)) if jacobian else _NO_X,
            np.empty((n, 3, 3)) if jacobian else _NO_H,
            np.zeros((n, NUM_JOINTS)) if "gravity" in needs else NO_ROWS,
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
