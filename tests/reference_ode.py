"""Independent reference: the paper's planar equations (PAPER.md section 1) with the Newtonian
unbalance force, integrated by scipy's solve_ivp. Shares no code with twin's MuJoCo path except
the design/machine/profile dataclasses that carry the numbers."""

from __future__ import annotations

import numpy as np
from scipy.integrate import solve_ivp

SIGNS = ((+1, +1, "spring"), (-1, +1, "spring"), (+1, -1, "damper"), (-1, -1, "damper"))


def rhs_factory(design, machine, profile):
    k, c = design.k, design.c
    vecs = np.array([[sx * (design.xs if kind == "spring" else design.xd),
                      sz * (design.zs if kind == "spring" else design.zd)] for sx, sz, kind in SIGNS])
    l0 = np.hypot(vecs[:, 0], vecs[:, 1])
    is_spring = np.array([kind == "spring" for _, _, kind in SIGNS])
    m, mur = machine.group_mass_kg, machine.unbalance_mass_kg * machine.unbalance_radius_m

    def element_forces(x, z, vx, vz):
        e = vecs - np.array([x, z])  # tub attachment -> anchor, current
        length = np.hypot(e[:, 0], e[:, 1])
        u = e / length[:, None]
        rate = -(u[:, 0] * vx + u[:, 1] * vz)  # dl/dt
        tension = np.where(is_spring, k * (length - l0), c * rate)
        return tension, u

    def rhs(t, y):
        x, z, vx, vz, beta = y
        tension, u = element_forces(x, z, vx, vz)
        fx, fz = (tension[:, None] * u).sum(axis=0)
        w, dw = float(profile.omega(t)), float(profile.domega(t))
        fx += mur * (w * w * np.cos(beta) + dw * np.sin(beta))
        fz += mur * (w * w * np.sin(beta) - dw * np.cos(beta))
        return [vx, vz, fx / m, fz / m, w]

    return rhs, element_forces


def reference(design, machine, profile, t_eval, rtol=1e-10, atol=1e-13):
    """x, z (m) and the cabinet force (hor, ver-downward) at t_eval."""
    rhs, element_forces = rhs_factory(design, machine, profile)
    sol = solve_ivp(rhs, (0.0, float(t_eval[-1])), [0, 0, 0, 0, machine.unbalance_angle_rad],
                    method="DOP853", t_eval=t_eval, rtol=rtol, atol=atol)
    assert sol.success, sol.message
    x, z, vx, vz, _ = sol.y
    f = np.zeros((len(t_eval), 2))
    for i in range(len(t_eval)):
        tension, u = element_forces(x[i], z[i], vx[i], vz[i])
        f[i] = -(tension[:, None] * u).sum(axis=0)  # on the cabinet: towards the tub
    return x, z, f[:, 0], -f[:, 1]


def reference_metrics(design, machine, profile, windows=None, dt=0.0005):
    """The twin's metric definitions applied to the reference trajectory (sampled at dt)."""
    from twin.metrics import compute_metrics
    from twin.simulation import Trajectory

    t = np.arange(int(round(profile.duration_s / dt)) + 1) * dt
    x, z, f_hor, f_ver = reference(design, machine, profile, t)
    zeros = np.zeros_like(t)
    traj = Trajectory(design=design, machine=machine, profile=profile, t=t, x=x, z=z, angle=zeros,
                      spin=zeros, spin_command=zeros, acc=np.zeros((t.size, 3)), tension=np.zeros((t.size, 4)),
                      force=np.stack([f_hor, -f_ver], axis=1))
    return compute_metrics(traj, windows)
