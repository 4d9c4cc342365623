"""Independent reference for the drive: the paper's planar group with gravity, its drum a degree of
freedom driven by a velocity servo, integrated by scipy's solve_ivp.

It shares no code with twin's MuJoCo path (only reference_ode's element forces and the design,
machine and profile dataclasses that carry the numbers). The group translates in x, z (no roll);
the drum turns by beta on an axle through the group's reference point, with its own spin inertia J_d
(plus the unbalance's own I_u) and the unbalance m_u at radius r at psi = beta + beta0. Newton's law
for the group and the unbalance, and the angular momentum of drum and unbalance about the moving
axle (twin's docs/paper.md frame: beta from +x towards +z, gravity -g z):

    M x'' - m_u r (sin psi w' + cos psi w^2)          = F_x
    M z'' + m_u r (cos psi w' - sin psi w^2)          = F_z - M g
    (J_d + I_u + m_u r^2) w' + m_u r (cos psi z'' - sin psi x'') = T - m_u g r cos psi

with F the elements' forces (reference_ode.System) and T the drive's torque: the servo's kv (u(t) - w),
u = w_cmd + J_ff w_cmd' / kv (the velocity servo with inertia feed-forward, J_ff = J_d + I_u + m_u r^2,
held continuous here where twin holds it over each step), and for a PI drive its integral term
ki (theta_cmd - beta), theta_cmd the integral of w_cmd (a state here). With a torque limit L the
servo's term and the integral term are each clipped to +-L and their sum to +-L (the PI drive's
clamps as docs/unbalance.md states them). The springs carry the group's weight at the drawn pose
(twin's equilibrium rest lengths). The state carries Q = the integral of T, so the mean torque over
any interval is exact.
"""

from __future__ import annotations

import dataclasses
import math

import numpy as np
from scipy.integrate import solve_ivp

from reference_ode import G, Element, Group, System, paper_group


@dataclasses.dataclass(frozen=True)
class Drive:
    kv: float = 100.0  # N m s / rad
    drum_iyy: float = 0.3  # kg m^2, the drum's own spin inertia (washer2d's)
    unbalance_iyy: float = 1e-5  # kg m^2, the unbalance body's own
    ki: float = 0.0  # N m / rad, a PI drive's integral gain (0: the velocity servo alone)
    limit: float = math.inf  # N m, the motor's torque limit


def weight_carrying(group: Group) -> Group:
    """The group with gravity on and its springs' rest lengths shortened so that the drawn pose holds
    its weight (each spring's tension's vertical parts sum to M g)."""
    springs = [e for e in group.elements if e.k > 0]
    up = sum(e.vector[1] / math.hypot(*e.vector) for e in springs)
    tension = group.total * G / up
    els = tuple(dataclasses.replace(e, rest=math.hypot(*e.vector) - tension / e.k) if e.k > 0 else e
                for e in group.elements)
    return dataclasses.replace(group, elements=els, gravity=True)


class DriveSystem:
    """The equations above; state (x, z, vx, vz, beta, w, Q, theta_cmd). The element forces are reference_ode's
    (System.element_forces), written out here in scalars for speed (tests check the two agree)."""

    def __init__(self, group: Group, profile, drive: Drive):
        self.g, self.profile, self.drive = group, profile, drive
        self.elements = System(group, profile)
        self.inertia = drive.drum_iyy + drive.unbalance_iyy + group.mu * group.r ** 2
        e = self.elements
        self.rows = [(float(sx), float(sz), float(ax), float(az), float(k), float(c), float(l0))
                     for (sx, sz), (ax, az), k, c, l0 in zip(e.sites, e.anchors, e.k, e.c, e.rest)]
        assert not e.friction.any() and not e.ns, "the drive reference has linear elements only"

    def command(self, t: float) -> tuple[float, float]:
        """(w_cmd, w_cmd') of a ramp profile (with its plateau), written out: docs/paper.md's
        N (1 - exp(-t / tau)), first towards the plateau's speed, from plateau_s on towards rpm."""
        p = self.profile
        assert p.kind == "ramp", "the drive reference runs ramp profiles"
        rpm = 2 * math.pi / 60
        n, tau = p.rpm * rpm, p.tau_s
        if not p.has_plateau:
            return n * -math.expm1(-t / tau), n / tau * math.exp(-t / tau)
        w_p = p.plateau_rpm * rpm
        if t < p.plateau_s:
            return w_p * -math.expm1(-t / tau), w_p / tau * math.exp(-t / tau)
        w_end = w_p * -math.expm1(-p.plateau_s / tau)
        e = math.exp(-(t - p.plateau_s) / tau)
        return w_end + (n - w_end) * (1 - e), (n - w_end) / tau * e

    def torque(self, t: float, w: float, beta: float = 0.0, theta_cmd: float = 0.0) -> float:
        d = self.drive
        w_cmd, dw_cmd = self.command(t)
        servo = min(max(d.kv * (w_cmd + self.inertia * dw_cmd / d.kv - w), -d.limit), d.limit)
        integral = min(max(d.ki * (theta_cmd - beta), -d.limit), d.limit) if d.ki else 0.0
        return min(max(servo + integral, -d.limit), d.limit)

    def forces(self, x: float, z: float, vx: float, vz: float) -> tuple[float, float]:
        fx = fz = 0.0
        for sx, sz, ax, az, k, c, l0 in self.rows:
            dx, dz = ax - (sx + x), az - (sz + z)
            length = math.sqrt(dx * dx + dz * dz)
            ux, uz = dx / length, dz / length
            tension = k * (length - l0) - c * (ux * vx + uz * vz)
            fx += tension * ux
            fz += tension * uz
        return fx, fz

    def rhs(self, t, y):
        g = self.g
        x, z, vx, vz, beta, w, _, theta_cmd = y
        fx, fz = self.forces(x, z, vx, vz)
        psi = beta + g.beta0
        c, s = math.cos(psi), math.sin(psi)
        mr, m = g.mu * g.r, g.total
        tq = self.torque(t, w, beta, theta_cmd)
        # A = [[m, 0, -mr s], [0, m, mr c], [-mr s, mr c, J]]: eliminate x'' and z'' into the drum's row
        bx, bz = fx + mr * w * w * c, fz - m * G + mr * w * w * s
        bw = tq - mr * G * c
        dw = (bw + mr * s * bx / m - mr * c * bz / m) / (self.inertia - mr * mr / m)
        ax, az = (bx + mr * s * dw) / m, (bz - mr * c * dw) / m
        return [vx, vz, ax, az, w, dw, tq, self.command(t)[0]]


def reference_drive(design, machine, profile, t_eval, drive: Drive | None = None, rtol=1e-10, atol=1e-12,
                    max_step=math.inf):
    """(x, z (m), beta (rad), w (rad/s), T (N m), Q (N m s)) at t_eval of the paper's group (paper_group)
    with gravity, its drum driven by the drive from rest at the drawn pose; integrated piecewise on
    either side of the plateau's end, where the command's derivative jumps (max_step: solve_ivp's,
    where a clamp's corners need it)."""
    sys_ = DriveSystem(weight_carrying(paper_group(design, machine)), profile, drive or Drive())
    t_eval = np.asarray(t_eval, float)
    t_end = float(t_eval[-1])
    edges = [0.0] + ([profile.plateau_s] if profile.has_plateau and profile.plateau_s < t_end else []) + [t_end]
    y = np.zeros(8)
    out = np.empty((8, t_eval.size))
    for a, b in zip(edges[:-1], edges[1:]):
        last = b == t_end
        mask = (t_eval >= a) & ((t_eval <= b) if last else (t_eval < b))
        times = t_eval[mask] if last else np.append(t_eval[mask], b)
        sol = solve_ivp(sys_.rhs, (a, b), y, method="DOP853", t_eval=times, rtol=rtol, atol=atol, max_step=max_step)
        assert sol.success, sol.message
        out[:, mask] = sol.y[:, :mask.sum()]
        y = sol.y[:, -1]
    x, z, _, _, beta, w, q, theta_cmd = out
    torque = np.array([sys_.torque(t, wi, b, c) for t, wi, b, c in zip(t_eval, w, beta, theta_cmd)])
    return x, z, beta, w, torque, q


__all__ = ["Drive", "DriveSystem", "Element", "reference_drive", "weight_carrying"]
