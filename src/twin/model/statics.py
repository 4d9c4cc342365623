"""Statics of the oscillation group: the springs' weight-carrying preload, and the group's rest pose.

Two ways a model's springs can meet gravity (twin:rest_length, twin.model.contract):
- equilibrium: the drawn pose is the static equilibrium (the paper's convention, motion from
  equilibrium). The springs carry the group's weight with the tensions a linear sag would give them
  (T = diag(k) A^T K^+ G, K = A diag(k) A^T: for a symmetric pair that is W l / (2 zs) each), and
  their rest lengths are set so they hold exactly those tensions at the drawn pose.
- xml: rest lengths are what the XML says; the group then rests where the forces balance, found
  by Newton's method on the tub's joints before the run starts.
In both the unbalance counts as sitting on the drum axis: its weight's turning moment spins the
drum, it does not tilt the tub at rest.
"""

from __future__ import annotations

import math

import mujoco
import numpy as np

from twin.core.errors import ModelError

FORCE_TOL_N = 1e-9  # a residual generalised force below this (relative to the weight + 1 N) is equilibrium
MAX_NEWTON = 50
ROUNDING_FLOOR = 1e3  # a stalled Newton solve whose residual is within this many tolerances has converged
MAX_SAG = 0.5  # m or rad: the farthest a rest pose may lie from the drawn one
FD_STEP = 1e-7  # m or rad, the equilibrium solve's finite-difference step


def scratch(model: mujoco.MjModel, data: mujoco.MjData | None = None) -> mujoco.MjData:
    """data reset to the model's defaults (as a new MjData would be), or a new MjData (costly:
    its arena is megabytes)."""
    if data is None:
        return mujoco.MjData(model)
    mujoco.mj_resetData(model, data)
    return data


def tub_dofs(model: mujoco.MjModel, tub: int) -> list[int]:
    """The tub's own DOF indices (slides, hinges or its free joint)."""
    dofs = []
    for j in range(model.njnt):
        if model.jnt_bodyid[j] != tub:
            continue
        adr = int(model.jnt_dofadr[j])
        n = 6 if int(model.jnt_type[j]) == int(mujoco.mjtJoint.mjJNT_FREE) else 1
        dofs += list(range(adr, adr + n))
    return dofs


def _tendon_jacobian(model: mujoco.MjModel, data: mujoco.MjData) -> np.ndarray:
    J = np.zeros((model.ntendon, model.nv))
    mujoco.mju_sparse2dense(J, data.ten_J, model.ten_J_rownnz, model.ten_J_rowadr, model.ten_J_colind)
    return J


def gravity_force(model: mujoco.MjModel, data: mujoco.MjData, group: list[int], unbalance: int,
                  drum: int, gravity: np.ndarray) -> np.ndarray:
    """Generalised gravity force sum(m J^T g) on every DOF, the unbalance taken on the drum axis.

    data must hold kinematics (mj_kinematics + mj_comPos) of the pose.
    """
    out = np.zeros(model.nv)
    jacp = np.zeros((3, model.nv))
    axis_point = data.xpos[drum]  # the drum turns about its body's y axis through its origin (contract)
    axis = data.xmat[drum].reshape(3, 3)[:, 1]
    for b in group:
        m = float(model.body_mass[b])
        if m == 0:
            continue
        point = data.xipos[b].copy()
        if b == unbalance:
            point = axis_point + axis * float(axis @ (point - axis_point))
        mujoco.mj_jac(model, data, jacp, None, point, b)
        out += m * jacp.T @ gravity
    return out


def weight_tensions(model: mujoco.MjModel, springs: list[int], dofs: list[int], group: list[int],
                    unbalance: int, drum: int, gravity: np.ndarray, data: mujoco.MjData | None = None) -> np.ndarray:
    """Tensions (N, > 0 pulls) of the springs (tendon ids) that hold the group still at qpos0.

    Each spring carries k_e times its share of the linear sag under the weight, so a symmetric
    layout splits the weight evenly and any layout gets a unique, physical answer. Raises
    ModelError when the springs cannot hold the weight at the drawn pose. data: a scratch MjData.
    """
    data = scratch(model, data)
    mujoco.mj_kinematics(model, data)
    mujoco.mj_comPos(model, data)
    mujoco.mj_tendon(model, data)
    g = gravity_force(model, data, group, unbalance, drum, gravity)[dofs]
    A = _tendon_jacobian(model, data)[np.ix_(springs, dofs)].T  # (ndof, nspring): sum_e A_e T_e = g
    k = np.array([float(model.tendon_stiffness[i]) for i in springs])
    if np.any(k <= 0):
        bad = [model.tendon(i).name for i, ki in zip(springs, k) if ki <= 0]
        raise ModelError(f"spring(s) {', '.join(bad)} carry the weight but have no linear stiffness")
    K = A @ np.diag(k) @ A.T
    T = np.diag(k) @ A.T @ np.linalg.pinv(K, rcond=1e-12) @ g
    scale = float(np.abs(g).max()) + 1.0
    if np.abs(A @ T - g).max() > 1e-6 * scale:
        raise ModelError("the springs cannot hold the group's weight at the drawn pose (no set of spring "
                         "tensions balances it); move the anchors, or declare twin:rest_length xml and let "
                         "the tub settle")
    return T


def rest_length(length: float, tension: float, k: float, k2: float = 0.0, k3: float = 0.0) -> float:
    """The rest length at which a spring of force k x + k2 x^2 + k3 x^3 pulls with tension at length."""
    if tension == 0.0:
        return length
    if k2 == 0.0 and k3 == 0.0:
        return length - tension / k
    roots = np.roots([k3, k2, k, -tension]) if k3 else np.roots([k2, k, -tension])
    real = [float(r.real) for r in roots if abs(r.imag) < 1e-12 * max(1.0, abs(r.real))]
    x = min(real, key=lambda r: abs(r - tension / k))  # the branch the linear spring would take
    return length - x


def residual(model: mujoco.MjModel, data: mujoco.MjData, qpos: np.ndarray, dofs: list[int], group: list[int],
             unbalance: int, drum: int, gravity: np.ndarray) -> np.ndarray:
    """Passive plus gravity generalised force on the tub's DOFs at qpos, at rest."""
    data.qpos[:] = qpos
    data.qvel[:] = 0
    mujoco.mj_forward(model, data)
    return (data.qfrc_passive + gravity_force(model, data, group, unbalance, drum, gravity))[dofs]


def rest_pose(model: mujoco.MjModel, tub: int, group: list[int], unbalance: int, drum: int,
              gravity: np.ndarray, data: mujoco.MjData | None = None) -> np.ndarray | None:
    """qpos at which the group rests (tub DOFs moved, all else as drawn), or None if qpos0 already is.

    Friction is left out (it holds any pose near the equilibrium); springs, joint springs and
    gravity are in. Raises ModelError when Newton's method does not converge (no equilibrium, e.g.
    springs too weak for the weight). data: a scratch MjData.
    """
    dofs = tub_dofs(model, tub)
    data = scratch(model, data)
    qpos = model.qpos0.copy()
    weight = float(np.linalg.norm(gravity)) * float(sum(model.body_mass[b] for b in group))
    tol = FORCE_TOL_N * (weight + 1.0)
    r = residual(model, data, qpos, dofs, group, unbalance, drum, gravity)
    if np.abs(r).max() <= tol:
        return None
    n = len(dofs)
    floor = ROUNDING_FLOOR * tol
    for _ in range(MAX_NEWTON):
        jac = np.zeros((n, n))
        for j in range(n):
            for sign in (+1.0, -1.0):
                dq = np.zeros(model.nv)
                dq[dofs[j]] = sign * FD_STEP
                q = qpos.copy()
                mujoco.mj_integratePos(model, q, dq, 1.0)
                jac[:, j] += sign * residual(model, data, q, dofs, group, unbalance, drum, gravity) / (2 * FD_STEP)
        step = np.linalg.lstsq(jac, -r, rcond=None)[0]
        full = np.zeros(model.nv)
        full[dofs] = step
        mujoco.mj_integratePos(model, qpos, full, 1.0)
        before, r = np.abs(r).max(), residual(model, data, qpos, dofs, group, unbalance, drum, gravity)
        # converged: below the tolerance, or stalled at the forces' rounding floor (Newton no longer
        # halves a residual that is already a millionth of the weight)
        if np.abs(r).max() <= tol or (np.abs(r).max() <= floor and np.abs(r).max() > 0.5 * before):
            moved = np.zeros(model.nv)
            mujoco.mj_differentiatePos(model, moved, 1.0, model.qpos0, qpos)
            far = dofs[int(np.argmax(np.abs(moved[dofs])))]
            if abs(moved[far]) > MAX_SAG:
                joint = model.joint(int(model.dof_jntid[far])).name or f"DOF {far}"
                raise ModelError(f"the group rests {abs(moved[far]):.3g} (m or rad) from the drawn pose along {joint} "
                                 f"(a converged equilibrium, residual {np.abs(r).max():.3g} N); twin runs "
                                 f"from rest poses within {MAX_SAG:g} of the drawn one: draw the model near where it "
                                 "rests, or check the springs' rest lengths and stiffness against the group's weight")
            return qpos
    raise ModelError(f"the group has no static equilibrium near the drawn pose (residual force "
                     f"{np.abs(r).max():.3g} N after {MAX_NEWTON} Newton steps); check the springs' rest lengths "
                     "and stiffness against the group's weight")


def sag(model: mujoco.MjModel, qpos: np.ndarray | None, tub: int) -> tuple[float, ...]:
    """How far the rest pose lies from the drawn one, per tub DOF (m or rad)."""
    dofs = tub_dofs(model, tub)
    if qpos is None:
        return tuple(0.0 for _ in dofs)
    moved = np.zeros(model.nv)
    mujoco.mj_differentiatePos(model, moved, 1.0, model.qpos0, qpos)
    return tuple(float(moved[d]) for d in dofs)


def length_of(vector: np.ndarray) -> float:
    """Euclidean length, summed x*x + y**2 + z*z (the arithmetic the shipped results were made with)."""
    return math.sqrt(vector[0] * vector[0] + vector[1] ** 2 + vector[2] * vector[2])
