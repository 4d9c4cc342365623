"""Independent reference: the planar suspension equations, integrated by scipy's solve_ivp.

It shares no code with twin's MuJoCo path except the design/machine/profile dataclasses that carry
the numbers. The oscillation group is a planar rigid body at its reference point c (the drum axis)
that translates in x, z and, optionally, rolls by theta about the drum axis; it carries point
masses with their own inertia (tub, motor, counterweight, drum), the drum's spin inertia and the
unbalance, a point mass on the drum at psi = theta + beta(t) + beta0 (beta prescribed by the spin
profile: the Newtonian unbalance of docs/paper.md). Elements join a site on the group to a fixed
anchor: tension k (l - l0) + c dl/dt + F tanh((dl/dt) / v_eps) (ideal Coulomb friction for
v_eps -> 0) along the element. Newton-Euler about c gives a 3x3 (2x2 without roll) linear system
for (x'', z'', theta'') at every instant.

The paper's model (`paper_group`) is the special case: one 40 kg point mass, four elements
mirrored, no roll, no friction, gravity off (rest lengths = drawn lengths).

A controlled (semi-active) damper has c(t) = c + (c_high - c) s(t), its state s following the
command u with ds/dt = (u - s) / tau_s; the `schedule` law's u is 1 while the commanded drum speed
lies in [on_rpm, off_rpm] (its switching times found here by root-finding on the profile), and the
equations are integrated piecewise between them.
"""

from __future__ import annotations

import dataclasses
import math

import numpy as np
from scipy.integrate import solve_ivp
from scipy.optimize import brentq, fsolve

G = 9.81


@dataclasses.dataclass(frozen=True)
class Mass:
    """A part of the group fixed to the tub: mass (kg) at offset (x, z) from c, inertia about y (kg m^2)."""

    m: float
    x: float = 0.0
    z: float = 0.0
    iyy: float = 0.0


@dataclasses.dataclass(frozen=True)
class Element:
    """A spring/damper from a group site (offset from c, drawn) to a fixed anchor (drawn vector)."""

    site: tuple[float, float]
    vector: tuple[float, float]  # anchor - site at the drawn pose
    k: float = 0.0
    c: float = 0.0
    friction: float = 0.0  # N (Coulomb)
    rest: float | None = None  # rest length; None: the drawn length
    c_high: float | None = None  # a controlled damper's on-state coefficient (c is its off state)


@dataclasses.dataclass(frozen=True)
class Schedule:
    """The schedule law: u = 1 while on_rpm <= commanded speed <= off_rpm; response time tau_s."""

    on_rpm: float
    off_rpm: float
    tau_s: float

    def command(self, profile, t) -> np.ndarray:
        rpm = np.abs(profile.omega(np.asarray(t, float))) * 60.0 / (2.0 * math.pi)
        return ((rpm >= self.on_rpm) & (rpm <= self.off_rpm)).astype(float)

    def switches(self, profile, t_end: float, grid_s: float = 1e-3) -> list[float]:
        """The times in (0, t_end) where u changes, each refined to 1e-13 s by brentq."""
        t = np.arange(0.0, t_end + grid_s, grid_s)
        rpm = np.abs(profile.omega(t)) * 60.0 / (2.0 * math.pi)
        out = []
        for level in (self.on_rpm, self.off_rpm):
            f = rpm - level
            for i in np.flatnonzero(np.sign(f[:-1]) != np.sign(f[1:])):
                g = lambda s: float(np.abs(profile.omega(s))) * 60.0 / (2.0 * math.pi) - level  # noqa: E731
                out.append(brentq(g, t[i], t[i + 1], xtol=1e-13))
        return sorted(s for s in out if 0.0 < s < t_end)


@dataclasses.dataclass(frozen=True)
class Group:
    masses: tuple[Mass, ...]  # everything fixed to the tub, the drum's mass included (on the axis)
    elements: tuple[Element, ...]
    mu: float  # unbalance mass
    r: float  # unbalance radius
    beta0: float
    drum_iyy: float = 0.0  # the drum's spin inertia (turns with theta + beta)
    roll: bool = False
    gravity: bool = False
    control: Schedule | None = None  # the law of the elements with c_high

    @property
    def total(self) -> float:
        return sum(p.m for p in self.masses) + self.mu


def paper_group(design, machine, control: Schedule | None = None, c_high: float | None = None) -> Group:
    """The paper's planar model (docs/paper.md) for a design of the six and a Machine; with a
    control, both dampers are controlled (on state c_high)."""
    els = []
    for sx in (+1, -1):
        els.append(Element((0.0, 0.0), (sx * design.xs, design.zs), k=design.k))
    for sx in (+1, -1):
        els.append(Element((0.0, 0.0), (sx * design.xd, -design.zd), c=design.c,
                           c_high=c_high if control is not None else None))
    return Group((Mass(machine.group_mass_kg - machine.unbalance_mass_kg),), tuple(els),
                 machine.unbalance_mass_kg, machine.unbalance_radius_m, machine.unbalance_angle_rad,
                 control=control)


def _rot(a: float) -> np.ndarray:
    c, s = math.cos(a), math.sin(a)
    return np.array([[c, -s], [s, c]])


def _cross(a: np.ndarray, b: np.ndarray) -> float:
    return float(a[0] * b[1] - a[1] * b[0])


class System:
    """The equations of a Group under a spin profile; state (x, z, theta, vx, vz, omega_theta, beta)."""

    def __init__(self, group: Group, profile, v_eps: float = 1e-3):
        self.g, self.profile, self.v_eps = group, profile, v_eps
        els = group.elements
        self.sites = np.array([e.site for e in els], float)  # (n, 2), group frame
        self.anchors = self.sites + np.array([e.vector for e in els], float)  # world, fixed
        self.k = np.array([e.k for e in els])
        self.c = np.array([e.c for e in els])
        self.friction = np.array([e.friction for e in els])
        self.rest = np.array([e.rest if e.rest is not None else math.hypot(*e.vector) for e in els])
        self.pm = np.array([p.m for p in group.masses])
        self.poff = np.array([[p.x, p.z] for p in group.masses], float)
        self.inertia = sum(p.iyy for p in group.masses) + group.drum_iyy
        self.controlled = np.array([e.c_high is not None for e in els])
        self.dc = np.array([(e.c_high - e.c) if e.c_high is not None else 0.0 for e in els])
        self.ns = int(self.controlled.sum())
        self.s = np.zeros(self.ns)  # the controlled dampers' states, set by rhs before the forces
        self.u = 0.0  # the command on the current interval

    def element_forces(self, c, th, v, w, moving=True):
        """Tensions (N, n), unit vectors towards the anchors (n, 2) and attachment points (world, n, 2)."""
        p = c + (self.sites if th == 0.0 else self.sites @ _rot(th).T)
        d = self.anchors - p
        length = np.hypot(d[:, 0], d[:, 1])
        u = d / length[:, None]
        r = p - c
        pdot = v + w * np.stack([-r[:, 1], r[:, 0]], axis=1)
        rate = -np.einsum("ij,ij->i", u, pdot)
        t = self.k * (length - self.rest) + self.c * rate
        if self.ns:
            t[self.controlled] += self.dc[self.controlled] * self.s * rate[self.controlled]
        if moving and self.friction.any():
            t = t + self.friction * np.tanh(rate / self.v_eps)
        return t, u, p

    def accelerations(self, state, t):
        g = self.g
        x, z, th, vx, vz, w, beta = state
        c, v = np.array([x, z]), np.array([vx, vz])
        om, dom = float(self.profile.omega(t)), float(self.profile.domega(t))
        grav = np.array([0.0, -G]) if g.gravity else np.zeros(2)
        psi = th + beta + g.beta0
        if not g.roll:  # translation only: the parts fixed to the tub move with c, only the unbalance turns
            tension, u, _ = self.element_forces(c, 0.0, v, 0.0)
            du = np.array([g.r * math.cos(psi), g.r * math.sin(psi)])
            known = dom * np.array([-du[1], du[0]]) - om * om * du
            acc = (tension @ u + g.total * grav - g.mu * known) / g.total
            return np.array([acc[0], acc[1], 0.0])
        # point masses: m, d = p - c, angular rate, extra angular acceleration beyond theta
        d = np.vstack([self.poff @ _rot(th).T, _rot(psi) @ np.array([g.r, 0.0])])
        m = np.append(self.pm, g.mu)
        rate = np.append(np.full(len(self.pm), w), w + om)
        extra = np.append(np.zeros(len(self.pm)), dom)
        jd = np.stack([-d[:, 1], d[:, 0]], axis=1)
        tension, u, p = self.element_forces(c, th, v, w)
        f = tension[:, None] * u
        r = p - c
        known = extra[:, None] * jd - (rate * rate)[:, None] * d  # acceleration terms not multiplied by unknowns
        A = np.zeros((3, 3))
        A[0, 0] = A[1, 1] = m.sum()
        A[0:2, 2] = m @ jd
        A[2, 0], A[2, 1] = -(m @ d[:, 1]), m @ d[:, 0]
        A[2, 2] = m @ np.einsum("ij,ij->i", d, d) + self.inertia
        b = np.zeros(3)
        b[:2] = f.sum(axis=0) + m.sum() * grav - m @ known
        mg_minus_known = m[:, None] * (grav - known)
        b[2] = (np.sum(r[:, 0] * f[:, 1] - r[:, 1] * f[:, 0])
                + np.sum(d[:, 0] * mg_minus_known[:, 1] - d[:, 1] * mg_minus_known[:, 0]) - g.drum_iyy * dom)
        return np.linalg.solve(A, b)

    def rhs(self, t, y):
        self.s = y[7:]
        acc = self.accelerations(y[:7], t)
        ds = (self.u - y[7:]) / self.g.control.tau_s if self.ns else []
        return [y[3], y[4], y[5], acc[0], acc[1], acc[2], float(self.profile.omega(t)), *ds]

    def rest_pose(self) -> np.ndarray:
        """(x, z, theta) where the group rests under gravity, the unbalance on the drum axis."""
        g = self.g
        if not g.gravity:
            return np.zeros(3)
        grav = np.array([0.0, -G])

        def residual(q):
            c, th = q[:2], q[2] if g.roll else 0.0
            R = _rot(th)
            force = g.total * grav
            torque = sum(_cross(R @ np.array([p.x, p.z]), p.m * grav) for p in g.masses)
            tension, u, p = self.element_forces(c, th, np.zeros(2), 0.0, moving=False)
            f = tension[:, None] * u
            force = force + f.sum(axis=0)
            torque += float(np.sum((p - c)[:, 0] * f[:, 1] - (p - c)[:, 1] * f[:, 0]))
            return [force[0], force[1], torque if g.roll else q[2]]

        q, info, ok, msg = fsolve(residual, np.zeros(3), full_output=True, xtol=1e-13)
        assert ok == 1, msg
        return q


def _solve(sys_: System, y0, t_eval, method, rtol, atol) -> np.ndarray:
    """The state at t_eval (columns), integrated piecewise between the control's switching times."""
    t_end = float(t_eval[-1])
    edges = [0.0] + (sys_.g.control.switches(sys_.profile, t_end) if sys_.ns else []) + [t_end]
    out = np.empty((len(y0), len(t_eval)))
    y = np.asarray(y0, float)
    for a, b in zip(edges[:-1], edges[1:]):
        if sys_.ns:
            sys_.u = float(sys_.g.control.command(sys_.profile, 0.5 * (a + b)))
        last = b == t_end
        mask = (t_eval >= a) & ((t_eval <= b) if last else (t_eval < b))
        times = t_eval[mask] if last else np.append(t_eval[mask], b)  # the interval's end starts the next
        sol = solve_ivp(sys_.rhs, (a, b), y, method=method, t_eval=times, rtol=rtol, atol=atol)
        assert sol.success, sol.message
        out[:, mask] = sol.y[:, :mask.sum()]
        y = sol.y[:, -1]
    return out


def reference(group: Group, profile, t_eval, rtol=1e-10, atol=1e-13, v_eps=1e-3, method=None, states=False):
    """x, z (m, from the rest pose), theta (rad) and the dynamic cabinet force (hor, ver-downward);
    states=True adds the controlled dampers' states s (n_controlled, len(t_eval))."""
    sys_ = System(group, profile, v_eps)
    q0 = sys_.rest_pose()
    y0 = [q0[0], q0[1], q0[2], 0.0, 0.0, 0.0, 0.0] + [0.0] * sys_.ns
    friction = any(e.friction for e in group.elements)
    y = _solve(sys_, y0, np.asarray(t_eval, float), method or ("LSODA" if friction else "DOP853"), rtol, atol)
    x, z, th, vx, vz, w = y[:6]
    s = y[7:]
    f = np.zeros((len(t_eval), 2))
    for i in range(len(t_eval)):
        sys_.s = s[:, i]
        tension, u, _ = sys_.element_forces(np.array([x[i], z[i]]), th[i], np.array([vx[i], vz[i]]), w[i])
        f[i] = -(tension[:, None] * u).sum(axis=0)  # on the cabinet: towards the tub
    tension, u, _ = sys_.element_forces(q0[:2], q0[2], np.zeros(2), 0.0, False)
    static = -(tension[:, None] * u).sum(axis=0)
    f = f - static  # the dynamic part (the weight the springs carry at rest is taken out)
    out = (x - q0[0], z - q0[1], th - q0[2], f[:, 0], -f[:, 1])
    return out + (s,) if states else out


def reference_metrics(design, machine, profile, windows=None, dt=0.0005, group: Group | None = None, **kw):
    """The twin's metric definitions applied to the reference trajectory (sampled at dt)."""
    from twin.core.metrics import compute_metrics
    from twin.sim.simulation import Trajectory

    group = group or paper_group(design, machine)
    t = np.arange(int(round(profile.duration_s / dt)) + 1) * dt
    x, z, _, f_hor, f_ver = reference(group, profile, t, **kw)
    zeros = np.zeros_like(t)
    traj = Trajectory(design=design, machine=machine, profile=profile, t=t, x=x, z=z, angle=zeros,
                      spin=profile.omega(t), spin_command=profile.omega(t), acc=np.zeros((t.size, 3)),
                      tension=np.zeros((t.size, len(group.elements))), force=np.stack([f_hor, -f_ver], axis=1))
    return compute_metrics(traj, windows)
