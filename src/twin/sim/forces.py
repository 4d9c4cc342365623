"""Forces from a rollout's sensors: what the group puts on the cabinet, and each element's tension.

The cabinet force counts every coupling the model has (springs, dampers, friction, bump stops,
joint springs and dampers, equalities): the group's bodies move only under gravity and what the
cabinet gives them, so the force from the cabinet is sum(m_i a_i) - M g over the group's bodies,
with a_i the acceleration of body i's centre of mass. MuJoCo's framelinacc reads a_i - g, so the
force is sum(m_i s_i) for the sensor readings s_i, and the cabinet feels the opposite. The
dynamic part (what the stepping check adds to the machine's weight) is that minus the group's
static weight.
"""

from __future__ import annotations

from collections.abc import Sequence

import mujoco
import numpy as np

from twin.model.contract import body_sensors, com_sensor


class Slices:
    """sensordata column ranges by sensor name, resolved once (all models of a batch share a layout)."""

    def __init__(self, model: mujoco.MjModel):
        self.model = model

    def has(self, name: str) -> bool:
        return mujoco.mj_name2id(self.model, mujoco.mjtObj.mjOBJ_SENSOR, name) >= 0

    def __call__(self, sens: np.ndarray, name: str) -> np.ndarray:
        i = self.model.sensor(name).id
        adr, dim = self.model.sensor_adr[i], self.model.sensor_dim[i]
        out = sens[..., adr:adr + dim]
        return out[..., 0] if dim == 1 else out


def cabinet_force(models: Sequence[mujoco.MjModel], sens: np.ndarray, get: Slices, group: Sequence[str]) -> np.ndarray:
    """Dynamic force of the group on the cabinet, world (x, y, z) (N), (nbatch, nstep, 3).

    -(sum m_i s_i) is the whole force on the cabinet; adding back the static weight M g leaves the
    dynamic part, zero at rest.
    """
    ids = [models[0].body(b).id for b in group]
    masses = np.array([[m.body_mass[i] for i in ids] for m in models])  # (nbatch, nbody)
    total = np.zeros(sens.shape[:2] + (3,))
    for j, body in enumerate(group):
        if not np.any(masses[:, j]):
            continue
        total += masses[:, j, None, None] * get(sens, com_sensor(body))
    weight = masses.sum(axis=1)[:, None] * np.array([m.opt.gravity for m in models])  # M g (vector)
    return -total - weight[:, None, :]


def passive_tensions(models: Sequence[mujoco.MjModel], sens: np.ndarray, get: Slices, elements) -> np.ndarray:
    """Spring and viscous axial force of each element (N, > 0 pulls), (nbatch, nstep, nelement),
    from its length and rate sensors (MuJoCo has no passive tendon force output)."""
    ids = [models[0].tendon(e.name).id for e in elements]
    k = np.array([m.tendon_stiffness[ids] for m in models])[:, None, :]
    kp = np.array([m.tendon_stiffnesspoly[ids] for m in models])[:, None, :, :]
    c = np.array([m.tendon_damping[ids] for m in models])[:, None, :]
    cp = np.array([m.tendon_dampingpoly[ids] for m in models])[:, None, :, :]
    lo, hi = (np.array([m.tendon_lengthspring[ids, j] for m in models])[:, None, :] for j in (0, 1))
    length = np.stack([get(sens, e.sensors["length"]) for e in elements], axis=-1)
    rate = np.stack([get(sens, e.sensors["velocity"]) for e in elements], axis=-1)
    x = np.where(length > hi, length - hi, np.where(length < lo, length - lo, 0.0))
    out = k * x + c * rate
    if kp.any():
        out += kp[..., 0] * x**2 + kp[..., 1] * x**3
    if cp.any():
        out += cp[..., 0] * rate * np.abs(rate) + cp[..., 1] * rate**3
    return out


def directions(sens: np.ndarray, get: Slices, elements) -> np.ndarray:
    """Unit vector from each element's tub site to its anchor, world, (nbatch, nstep, nelement, 3)."""
    d = np.stack([get(sens, e.sensors["cabinet_pos"]) - get(sens, e.sensors["tub_pos"]) for e in elements], axis=-2)
    return d / np.linalg.norm(d, axis=-1, keepdims=True)


def friction_tensions(force_on_group: np.ndarray, passive: np.ndarray, units: np.ndarray,
                      friction: np.ndarray, axes: np.ndarray) -> np.ndarray | None:
    """The friction part of each friction element's tension, by least squares, or None.

    force_on_group (nbatch, nstep, 3): the whole force from the cabinet (sum m s); passive: the
    spring/viscous tensions; units: element directions; friction: bool mask of friction elements;
    axes (naxis, 3): the directions the tub can translate in. The friction forces are what the
    passive ones leave of the cabinet's force; they are separable when the friction elements'
    directions, projected on the tub's axes, are independent (else None).
    """
    rest = force_on_group - np.einsum("bne,bnei->bni", passive, units)
    fu = units[:, :, friction, :] @ axes.T  # (b, n, nf, naxis)
    r = rest @ axes.T  # (b, n, naxis)
    a = np.swapaxes(fu, -1, -2)  # (b, n, naxis, nf)
    if a.shape[-1] > a.shape[-2]:
        return None
    s = np.linalg.svd(a, compute_uv=False)
    if np.any(s[..., -1] < 1e-6 * np.maximum(s[..., 0], 1e-300)):
        return None
    ata = np.swapaxes(a, -1, -2) @ a
    atb = np.swapaxes(a, -1, -2) @ r[..., None]
    return np.linalg.solve(ata, atb)[..., 0]


def cross(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """a x b over the last axis, broadcast (np.cross's general path costs several times this)."""
    a0, a1, a2 = a[..., 0], a[..., 1], a[..., 2]
    b0, b1, b2 = b[..., 0], b[..., 1], b[..., 2]
    return np.stack([a1 * b2 - a2 * b1, a2 * b0 - a0 * b2, a0 * b1 - a1 * b0], axis=-1)


def rotate(q: np.ndarray, v: np.ndarray) -> np.ndarray:
    """v rotated by unit quaternions q (w, x, y, z), broadcast over leading axes."""
    w, u = q[..., :1], q[..., 1:]
    t = 2.0 * cross(u, v)
    return v + w * t + cross(u, t)


def group_wrench(models: Sequence[mujoco.MjModel], sens: np.ndarray, get: Slices, group: Sequence[str],
                 point: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """The whole force and moment (about point, (nbatch, nstep, 3)) the group puts on the cabinet,
    world axes, each (nbatch, nstep, 3), its weight included.

    Newton-Euler over the group's bodies (the cabinet and gravity are all that act on them from
    outside): the cabinet's force on the group is sum m_i (a_i - g), its moment about P is
    sum (x_i - P) x m_i (a_i - g) + sum dL_i/dt with L_i = I_i w_i about each centre of mass, so
    dL_i/dt = I_i alpha_i + w_i x I_i w_i (the drum's gyroscopic moment included). The cabinet feels
    the opposite. Every coupling the model has is counted, as in cabinet_force.
    """
    ids = [models[0].body(b).id for b in group]
    force = np.zeros(sens.shape[:2] + (3,))
    moment = np.zeros_like(force)
    for j, body in enumerate(group):
        masses = np.array([m.body_mass[ids[j]] for m in models])[:, None, None]
        if not np.any(masses):
            continue
        names = body_sensors(body)
        s = get(sens, com_sensor(body))
        x, q, w, alpha = (get(sens, names[k]) for k in ("pos", "quat", "angvel", "angacc"))
        inertia = np.array([m.body_inertia[ids[j]] for m in models])[:, None, :]
        iquat = np.array([m.body_iquat[ids[j]] for m in models])[:, None, :]
        frame = _multiply(q, np.broadcast_to(iquat, q.shape))  # principal axes, world
        conj = frame * np.array([1.0, -1.0, -1.0, -1.0])
        iw = rotate(frame, inertia * rotate(conj, w))
        dl = rotate(frame, inertia * rotate(conj, alpha)) + cross(w, iw)
        force += masses * s
        moment += cross(x - point, masses * s) + dl
    return -force, -moment


def _multiply(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Quaternion products a b (w, x, y, z), broadcast."""
    aw, av = a[..., :1], a[..., 1:]
    bw, bv = b[..., :1], b[..., 1:]
    return np.concatenate([aw * bw - np.sum(av * bv, axis=-1, keepdims=True),
                           aw * bv + bw * av + cross(av, bv)], axis=-1)
