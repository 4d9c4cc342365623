"""Natural frequencies, mode shapes, damping ratios and critical spin speeds of the suspension.

The tub's two translations are linearised about equilibrium with the drum held (its angle and
speed frozen, so the whole group, unbalance included, moves as one mass): MuJoCo's generalised
forces (qfrc_passive - qfrc_bias) are differentiated by central differences in qpos and qvel,
giving M x'' + C x' + K x = 0 for (x, z). An unbalance spinning at w excites a mode when w equals
its natural frequency: that spin speed is the mode's critical speed. The response to a rotating
unbalance (force m_u r w^2) peaks a little above it, at w_n / sqrt(1 - 2 zeta^2).
"""

from __future__ import annotations

import dataclasses
import math

import mujoco
import numpy as np
import scipy.linalg
import scipy.signal

from twin.core.design import Design
from twin.core.errors import DivergedError
from twin.core.machine import Machine
from twin.model.twin_model import GRAVITY, TwinModel, default_machine
from twin.core.profiles import RPM, SpinProfile
from twin.sim.simulation import SimOptions, simulate

FD_STEP_M = 1e-6  # central-difference step in qpos (m) and qvel (m/s): the forces are smooth there
RIGID_HZ = 1e-4  # a mode below this has no restoring force (e.g. vertical springs, no preload)


@dataclasses.dataclass(frozen=True)
class Mode:
    """One suspension mode: undamped frequency, modal damping ratio, shape and spin speeds."""

    natural_hz: float
    damping_ratio: float  # NaN for a rigid (zero-frequency) mode
    damped_hz: float  # natural_hz sqrt(1 - zeta^2); 0 when overdamped
    shape: tuple[float, ...]  # unit displacement per tub DOF (labels), largest component positive
    critical_rpm: float  # spin speed at the natural frequency
    peak_rpm: float  # where the response to a rotating unbalance peaks; NaN if it has no peak
    labels: tuple[str, ...] = ("x", "z")  # tub DOFs: x y z (m) and rx ry rz (rad) of a free tub

    @property
    def axis(self) -> str:
        """The DOF the mode mostly moves in ('x' or 'z' for the planar tub)."""
        return self.labels[int(np.argmax(np.abs(self.shape)))]

    def as_dict(self) -> dict:
        return {"axis": self.axis, "natural_hz": self.natural_hz, "damped_hz": self.damped_hz,
                "damping_ratio": self.damping_ratio, **{f"shape_{k}": v for k, v in zip(self.labels, self.shape)},
                "critical_rpm": self.critical_rpm, "peak_rpm": self.peak_rpm}


@dataclasses.dataclass(frozen=True)
class Modal:
    """The linearised tub (SI, rows/columns x then z) and its modes, lowest frequency first."""

    mass: np.ndarray  # kg
    stiffness: np.ndarray  # N/m
    damping: np.ndarray  # N s/m
    modes: tuple[Mode, ...]
    poles: np.ndarray  # eigenvalues of the state matrix (1/s), exact for any damping
    damping_coupling: float  # |off-diagonal| / diagonal of the modal damping: 0 = modes uncoupled


def tub_dofs(twin: TwinModel, model: mujoco.MjModel) -> tuple[list[int], tuple[str, ...]]:
    """The tub's DOF indices and labels: its slide joints (x, z, ...) or its free joint (6 DOF)."""
    tub = model.body(twin.contract.tub).id
    dofs, labels = [], []
    for j in range(model.njnt):
        if model.jnt_bodyid[j] != tub:
            continue
        adr = int(model.jnt_dofadr[j])
        if int(model.jnt_type[j]) == int(mujoco.mjtJoint.mjJNT_FREE):
            dofs += list(range(adr, adr + 6))
            labels += ["x", "y", "z", "rx", "ry", "rz"]
        else:
            dofs.append(adr)
            axis = "xyz"[int(np.argmax(np.abs(model.jnt_axis[j])))]
            labels.append(axis if int(model.jnt_type[j]) == int(mujoco.mjtJoint.mjJNT_SLIDE) else "r" + axis)
    return dofs, tuple(labels)


def tub_matrices(twin: TwinModel, design: Design | None = None, machine: Machine | None = None,
                 gravity: bool | None = None, step: float = FD_STEP_M) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """M, K, C of the tub's DOFs about equilibrium, from MuJoCo, with the drum (and cabinet) held."""
    return _matrices(twin, twin.compile(design, machine, gravity=gravity), step)


def _matrices(twin: TwinModel, model: mujoco.MjModel, step: float = FD_STEP_M):
    data = mujoco.MjData(model)
    dofs, _ = tub_dofs(twin, model)
    rest = twin.rest_pose(model)
    rest = model.qpos0.copy() if rest is None else rest

    def force(dq: np.ndarray, dv: np.ndarray) -> np.ndarray:
        mujoco.mj_resetData(model, data)
        data.qpos[:] = rest
        full = np.zeros(model.nv)
        full[dofs] = dq
        mujoco.mj_integratePos(model, data.qpos, full, 1.0)  # handles the free joint's quaternion
        data.qvel[dofs] += dv
        mujoco.mj_forward(model, data)
        return (data.qfrc_passive - data.qfrc_bias)[dofs].copy()

    full = np.zeros((model.nv, model.nv))
    mujoco.mj_resetData(model, data)
    data.qpos[:] = rest
    mujoco.mj_forward(model, data)
    mujoco.mj_fullM(model, data, full)  # mujoco 4 signature: mj_fullM(model, data, dst)
    mass = full[np.ix_(dofs, dofs)]
    n = len(dofs)
    stiffness, damping = np.zeros((n, n)), np.zeros((n, n))
    zero = np.zeros(n)
    for j in range(n):
        e = np.zeros(n)
        e[j] = step
        stiffness[:, j] = -(force(e, zero) - force(-e, zero)) / (2 * step)
        damping[:, j] = -(force(zero, e) - force(zero, -e)) / (2 * step)
    return mass, stiffness, damping


def closed_form_matrices(design: Design, machine: Machine, gravity: bool = False):
    """M, K, C of the paper's layout by hand: K = sum k u u^T + (T / l)(I - u u^T) over the springs
    (T the preload that carries the weight under gravity), C = sum c u u^T over the dampers."""
    mass = machine.group_mass_kg * np.eye(2)
    stiffness, damping = np.zeros((2, 2)), np.zeros((2, 2))
    ls, ld = math.hypot(design.xs, design.zs), math.hypot(design.xd, design.zd)
    tension = machine.group_mass_kg * GRAVITY * ls / (2 * design.zs) if gravity else 0.0
    for sx in (+1, -1):
        u = np.array([sx * design.xs, design.zs]) / ls
        stiffness += design.k * np.outer(u, u) + tension / ls * (np.eye(2) - np.outer(u, u))
        w = np.array([sx * design.xd, -design.zd]) / ld
        damping += design.c * np.outer(w, w)
    return mass, stiffness, damping


def modes_of(mass: np.ndarray, stiffness: np.ndarray, damping: np.ndarray,
             labels: tuple[str, ...] = ("x", "z")) -> Modal:
    """Modes of M x'' + C x' + K x = 0: undamped shapes and frequencies (K phi = w^2 M phi), modal
    damping ratios phi^T C phi / (2 w) for mass-normalised phi, and the exact state-space poles."""
    ks = 0.5 * (stiffness + stiffness.T)  # FD noise aside, K and C of springs/dampers are symmetric
    cs = 0.5 * (damping + damping.T)
    w2, phi = scipy.linalg.eigh(ks, mass)  # phi^T M phi = I
    out = []
    for i in np.argsort(w2):
        wn = math.sqrt(max(w2[i], 0.0))
        fn = wn / (2 * math.pi)
        v = phi[:, i]
        shape = v / np.linalg.norm(v)
        shape = shape * np.sign(shape[np.argmax(np.abs(shape))])
        if fn < RIGID_HZ:
            zeta, fd, peak = float("nan"), 0.0, float("nan")
            fn = 0.0
        else:
            zeta = float(v @ cs @ v / (2 * wn))
            fd = fn * math.sqrt(1 - zeta**2) if zeta < 1 else 0.0
            peak = 60 * fn / math.sqrt(1 - 2 * zeta**2) if zeta**2 < 0.5 else float("nan")
        out.append(Mode(natural_hz=fn, damping_ratio=zeta, damped_hz=fd, shape=tuple(float(v) for v in shape),
                        critical_rpm=60 * fn, peak_rpm=peak, labels=labels))
    n = len(mass)
    minv = np.linalg.inv(mass)
    state = np.block([[np.zeros((n, n)), np.eye(n)], [-minv @ stiffness, -minv @ damping]])
    poles = np.linalg.eigvals(state)
    poles = poles[np.lexsort((poles.real, np.abs(poles.imag)))]
    modal_c = phi.T @ cs @ phi
    diag = np.sqrt(np.abs(np.outer(np.diag(modal_c), np.diag(modal_c))))
    off = np.abs(modal_c - np.diag(np.diag(modal_c)))
    coupling = float(np.max(np.where(diag > 0, off / np.where(diag > 0, diag, 1), 0.0)))
    return Modal(mass=mass, stiffness=stiffness, damping=damping, modes=tuple(out), poles=poles,
                 damping_coupling=coupling)


def modes(twin: TwinModel, design: Design | None = None, machine: Machine | None = None,
          gravity: bool | None = None) -> Modal:
    """The suspension's modes about equilibrium, linearised from the MuJoCo model."""
    model = twin.compile(design, machine, gravity=gravity)
    _, labels = tub_dofs(twin, model)
    return modes_of(*_matrices(twin, model), labels=labels)


# -- cross-check: the resonance of a slow spin sweep ----------------------------------------------
@dataclasses.dataclass(frozen=True)
class SweepPeak:
    """Spin speeds (rpm) where the response envelope of one axis peaks on a slow run-up and run-down."""

    axis: str
    up_rpm: float
    down_rpm: float

    @property
    def rpm(self) -> float:
        """Mean of up and down: the sweep's lag shifts them by about the same amount either way."""
        return 0.5 * (self.up_rpm + self.down_rpm)


def sweep_profiles(top_rpm: float, sweep_s: float) -> tuple[SpinProfile, SpinProfile]:
    """A slow linear run-up 0 -> top and a run-down top -> 0 (after a hold that lets the
    start-up transient die), both over sweep_s, same duration (one batch)."""
    hold = 0.25 * sweep_s
    up = SpinProfile(kind="table", times_s=(0.0, sweep_s, sweep_s + hold), rpms=(0.0, top_rpm, top_rpm),
                     rpm=top_rpm, duration_s=sweep_s + hold, source="sweep up")
    # The run-down starts at top speed: the drum is spun up quickly first, then held.
    down = SpinProfile(kind="table", times_s=(0.0, 0.1 * hold, hold, hold + sweep_s),
                       rpms=(0.0, top_rpm, top_rpm, 0.0), rpm=top_rpm, duration_s=sweep_s + hold,
                       source="sweep down")
    return up, down


def envelope_peak_rpm(t: np.ndarray, y: np.ndarray, spin: np.ndarray, mask: np.ndarray) -> float:
    """Spin speed (rpm) at the largest Hilbert envelope of y within mask."""
    env = np.abs(scipy.signal.hilbert(y - np.mean(y)))
    idx = np.flatnonzero(mask)
    i = idx[np.argmax(env[idx])]
    return float(spin[i] / RPM)


def sweep_resonances(twin: TwinModel, design: Design | None = None, machine: Machine | None = None,
                     top_rpm: float = 400.0, sweep_s: float = 120.0,
                     options: SimOptions | None = None) -> dict[str, SweepPeak]:
    """Envelope peaks of x and z on a slow linear sweep up and down (one batched simulation)."""
    up, down = sweep_profiles(top_rpm, sweep_s)
    hold = 0.25 * sweep_s
    design = design or twin.design
    machine = machine or default_machine(twin)
    tr_up, tr_down = simulate(twin, [design, design], [machine, machine], [up, down], options)
    for tr, which in ((tr_up, "run-up"), (tr_down, "run-down")):
        if not tr.ok:
            raise DivergedError(f"the slow {which} sweep diverged ({tr.message}); no resonance to report")
    out = {}
    for axis in ("x", "z"):
        # Skip the ends: the Hilbert transform's edge effects and the down run's fast spin-up.
        m_up = (tr_up.t > 0.05 * sweep_s) & (tr_up.t < sweep_s)
        m_down = (tr_down.t > hold + 0.02 * sweep_s) & (tr_down.t < hold + 0.95 * sweep_s)
        out[axis] = SweepPeak(axis=axis,
                              up_rpm=envelope_peak_rpm(tr_up.t, getattr(tr_up, axis), tr_up.spin, m_up),
                              down_rpm=envelope_peak_rpm(tr_down.t, getattr(tr_down, axis), tr_down.spin, m_down))
    return out
