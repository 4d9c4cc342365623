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

Speed: one group's equations are written out in scalars (System.rhs_one), several groups of one
structure are integrated together as one system on arrays (`reference` given a list, and
`reference_metrics_batch`: one solve_ivp for all of them); tests/test_reference_ode.py holds the
two forms to each other.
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


def _stacked(groups: list[Group], get) -> np.ndarray:
    """One array of a value per group; a single group keeps its own shape."""
    return np.array([get(g) for g in groups], float) if len(groups) > 1 else np.array(get(groups[0]), float)


class System:
    """The equations of a Group under a spin profile; state (x, z, theta, vx, vz, omega_theta, beta).

    Given a sequence of Groups of one structure (the same elements, masses, roll, gravity and
    control law), the same equations run on all of them at once: every array gains a leading axis
    of one row per group, so solve_ivp integrates them as one system (scipy steps Python once per
    step for all of them; its step control then holds the RMS of their errors to the tolerance).
    Every function broadcasts over leading axes: the element arrays are (groups, n) or (n,), a state
    array is (..., groups) or (...), and a time axis goes in front."""

    def __init__(self, group: Group | list[Group], profile, v_eps: float = 1e-3):
        groups = list(group) if isinstance(group, (list, tuple)) else [group]
        first = groups[0]
        for g in groups[1:]:
            same = (len(g.elements) == len(first.elements) and len(g.masses) == len(first.masses)
                    and (g.roll, g.gravity, g.control) == (first.roll, first.gravity, first.control)
                    and [e.c_high is None for e in g.elements] == [e.c_high is None for e in first.elements])
            assert same, "groups integrated together must share their structure and control law"
        self.g, self.profile, self.v_eps = first, profile, v_eps
        self.batch = len(groups) if isinstance(group, (list, tuple)) else None
        self.sites = _stacked(groups, lambda g: [e.site for e in g.elements])  # (.., n, 2), group frame
        self.anchors = self.sites + _stacked(groups, lambda g: [e.vector for e in g.elements])  # world, fixed
        self.k = _stacked(groups, lambda g: [e.k for e in g.elements])
        self.c = _stacked(groups, lambda g: [e.c for e in g.elements])
        self.friction = _stacked(groups, lambda g: [e.friction for e in g.elements])
        self.rest = _stacked(groups, lambda g: [e.rest if e.rest is not None else math.hypot(*e.vector)
                                                for e in g.elements])
        self.pm = _stacked(groups, lambda g: [p.m for p in g.masses])
        self.poff = _stacked(groups, lambda g: [[p.x, p.z] for p in g.masses])
        self.inertia = _stacked(groups, lambda g: sum(p.iyy for p in g.masses) + g.drum_iyy)
        self.drum_iyy = _stacked(groups, lambda g: g.drum_iyy)
        self.mu = _stacked(groups, lambda g: g.mu)
        self.r = _stacked(groups, lambda g: g.r)
        self.beta0 = _stacked(groups, lambda g: g.beta0)
        self.total = _stacked(groups, lambda g: g.total)
        self.controlled = np.array([e.c_high is not None for e in first.elements])
        self.dc = _stacked(groups, lambda g: [(e.c_high - e.c) if e.c_high is not None else 0.0
                                              for e in g.elements])
        self.ns = int(self.controlled.sum())
        self.nstate = 7 + self.ns
        self.s = np.zeros(self.mu.shape + (self.ns,))  # the controlled dampers' states, set by rhs
        self.u = 0.0  # the command on the current interval
        if self.batch is None:  # rhs_one's rows: each element's numbers, then each part's
            slot = np.cumsum(self.controlled) - 1
            self.rows = [(float(sx), float(sz), float(ax), float(az), float(k), float(c), float(l0), float(fr),
                          int(slot[i]) if self.controlled[i] else -1, float(dc))
                         for i, ((sx, sz), (ax, az), k, c, l0, fr, dc) in enumerate(zip(
                             self.sites, self.anchors, self.k, self.c, self.rest, self.friction, self.dc))]
            self.parts = [(float(m), float(ox), float(oz)) for m, (ox, oz) in zip(self.pm, self.poff)]

    def element_forces(self, c, th, v, w, moving=True, s=None):
        """Tensions (N, (.., n)), unit vectors towards the anchors (.., n, 2) and attachment points
        (world, .., n, 2); s: the controlled dampers' states (.., ns), by default self.s."""
        t, ux, uz, px, pz = self.tensions(c, th, v, w, moving, s)
        return t, np.stack([ux, uz], axis=-1), np.stack([px, pz], axis=-1)

    def tensions(self, c, th, v, w, moving=True, s=None):
        """element_forces as separate x and z components (.., n); theta and its rate count only
        where the group rolls."""
        sx, sz = self.sites[..., 0], self.sites[..., 1]
        if self.g.roll:
            th, w = np.asarray(th, float)[..., None], np.asarray(w, float)[..., None]
            cos, sin = np.cos(th), np.sin(th)
            rx, rz = cos * sx - sin * sz, sin * sx + cos * sz  # the sites from c, in the world
        else:
            rx, rz = sx, sz
        px, pz = c[..., 0, None] + rx, c[..., 1, None] + rz
        dx, dz = self.anchors[..., 0] - px, self.anchors[..., 1] - pz
        length = np.hypot(dx, dz)
        ux, uz = dx / length, dz / length
        if self.g.roll:
            rate = -(ux * (v[..., 0, None] - w * rz) + uz * (v[..., 1, None] + w * rx))
        else:
            rate = -(ux * v[..., 0, None] + uz * v[..., 1, None])
        t = self.k * (length - self.rest) + self.c * rate
        if self.ns:
            t[..., self.controlled] += self.dc[..., self.controlled] * (self.s if s is None else s) \
                * rate[..., self.controlled]
        if moving and self.friction.any():
            t = t + self.friction * np.tanh(rate / self.v_eps)
        return t, ux, uz, px, pz

    def accelerations(self, state, t):
        """(x'', z'', theta'') (.., 3) of the states (.., 7) at time t."""
        g = self.g
        th, w, beta = state[..., 2], state[..., 5], state[..., 6]
        c, v = state[..., 0:2], state[..., 3:5]
        om, dom = float(self.profile.omega(t)), float(self.profile.domega(t))
        gz = -G if g.gravity else 0.0
        psi = th + beta + self.beta0
        if not g.roll:  # translation only: the parts fixed to the tub move with c, only the unbalance turns
            tension, ux, uz, _, _ = self.tensions(c, th, v, w)
            dux, duz = self.r * np.cos(psi), self.r * np.sin(psi)
            kx, kz = dom * -duz - om * om * dux, dom * dux - om * om * duz
            ax = ((tension * ux).sum(axis=-1) - self.mu * kx) / self.total
            az = ((tension * uz).sum(axis=-1) + self.total * gz - self.mu * kz) / self.total
            return np.stack([ax, az, np.zeros_like(ax)], axis=-1)
        grav = np.array([0.0, gz])
        # point masses: m, d = p - c, angular rate, extra angular acceleration beyond theta
        cos, sin = np.cos(th)[..., None], np.sin(th)[..., None]
        ox, oz = self.poff[..., 0], self.poff[..., 1]
        dx = np.concatenate([cos * ox - sin * oz, (self.r * np.cos(psi))[..., None]], axis=-1)
        dz = np.concatenate([sin * ox + cos * oz, (self.r * np.sin(psi))[..., None]], axis=-1)
        m = np.concatenate([self.pm, self.mu[..., None]], axis=-1)
        wm = w[..., None] * np.ones_like(self.pm)
        rate = np.concatenate([wm, (w + om)[..., None]], axis=-1)
        extra = np.concatenate([np.zeros_like(wm), np.full_like(rate[..., :1], dom)], axis=-1)
        tension, ux, uz, px, pz = self.tensions(c, th, v, w)
        fx, fz = tension * ux, tension * uz
        rx, rz = px - c[..., 0, None], pz - c[..., 1, None]
        kx = extra * -dz - rate * rate * dx  # acceleration terms not multiplied by unknowns
        kz = extra * dx - rate * rate * dz
        msum = m.sum(axis=-1) * np.ones_like(th)
        A = np.zeros(th.shape + (3, 3))
        A[..., 0, 0] = A[..., 1, 1] = msum
        A[..., 0, 2], A[..., 1, 2] = (m * -dz).sum(axis=-1), (m * dx).sum(axis=-1)
        A[..., 2, 0], A[..., 2, 1] = -(m * dz).sum(axis=-1), (m * dx).sum(axis=-1)
        A[..., 2, 2] = (m * (dx * dx + dz * dz)).sum(axis=-1) + self.inertia
        b = np.zeros(th.shape + (3,))
        b[..., 0] = fx.sum(axis=-1) + msum * grav[0] - (m * kx).sum(axis=-1)
        b[..., 1] = fz.sum(axis=-1) + msum * grav[1] - (m * kz).sum(axis=-1)
        mgx, mgz = m * (grav[0] - kx), m * (grav[1] - kz)
        b[..., 2] = ((rx * fz - rz * fx).sum(axis=-1) + (dx * mgz - dz * mgx).sum(axis=-1)
                     - self.drum_iyy * dom)
        return np.linalg.solve(A, b[..., None])[..., 0]

    def rhs(self, t, y):
        if self.batch is None:
            return self.rhs_one(t, y)
        y = np.asarray(y).reshape(self.mu.shape + (self.nstate,))
        self.s = y[..., 7:]
        acc = self.accelerations(y, t)
        ds = (self.u - y[..., 7:]) / self.g.control.tau_s if self.ns else y[..., 7:]
        spin = np.full_like(y[..., :1], float(self.profile.omega(t)))
        return np.concatenate([y[..., 3:6], acc, spin, ds], axis=-1).ravel()

    def rhs_one(self, t, y) -> list[float]:
        """rhs of a single group, written out in scalars: the same equations as element_forces and
        accelerations (tests/test_reference_ode.py holds the two to 1e-12), a few times faster
        than numpy on arrays of a handful of elements."""
        g = self.g
        x, z, th, vx, vz, w, beta = (float(v) for v in y[:7])
        s = y[7:]
        om, dom = float(self.profile.omega(t)), float(self.profile.domega(t))
        co, si = (math.cos(th), math.sin(th)) if g.roll else (1.0, 0.0)
        fx = fz = tq = 0.0
        for sx, sz, ax, az, k, c, l0, fr, j, dc in self.rows:
            rx, rz = (co * sx - si * sz, si * sx + co * sz) if g.roll else (sx, sz)
            dx, dz = ax - (x + rx), az - (z + rz)
            length = math.sqrt(dx * dx + dz * dz)
            ux, uz = dx / length, dz / length
            rate = -(ux * (vx - w * rz) + uz * (vz + w * rx)) if g.roll else -(ux * vx + uz * vz)
            tension = k * (length - l0) + c * rate
            if j >= 0:
                tension += dc * float(s[j]) * rate
            if fr:
                tension += fr * math.tanh(rate / self.v_eps)
            fx += tension * ux
            fz += tension * uz
            tq += rx * tension * uz - rz * tension * ux
        gz = -G if g.gravity else 0.0
        psi = th + beta + g.beta0
        ux, uz = g.r * math.cos(psi), g.r * math.sin(psi)  # the unbalance from c
        if not g.roll:
            kx, kz = dom * -uz - om * om * ux, dom * ux - om * om * uz
            acc = ((fx - g.mu * kx) / g.total, (fz + g.total * gz - g.mu * kz) / g.total, 0.0)
        else:  # M a + A02 theta'' = b0, M b + A12 theta'' = b1, A02 a + A12 b + A22 theta'' = b2 (A symmetric)
            a02 = a12 = a22 = b0 = b1 = b2 = 0.0
            pts = [(m, co * ox - si * oz, si * ox + co * oz, w, 0.0) for m, ox, oz in self.parts]
            for m, dx, dz, rate, extra in pts + [(g.mu, ux, uz, w + om, dom)]:
                kx, kz = extra * -dz - rate * rate * dx, extra * dx - rate * rate * dz
                a02 -= m * dz
                a12 += m * dx
                a22 += m * (dx * dx + dz * dz)
                b0 -= m * kx
                b1 -= m * kz
                b2 += dx * m * (gz - kz) + dz * m * kx
            big = g.total
            b0, b1 = b0 + fx, b1 + fz + big * gz
            b2 += tq - g.drum_iyy * dom
            ath = (b2 - (a02 * b0 + a12 * b1) / big) / (a22 + float(self.inertia) - (a02 * a02 + a12 * a12) / big)
            acc = ((b0 - a02 * ath) / big, (b1 - a12 * ath) / big, ath)
        ds = [(self.u - float(v)) / g.control.tau_s for v in s] if self.ns else []
        return [vx, vz, w, *acc, om, *ds]

    def rest_pose(self) -> np.ndarray:
        """(x, z, theta) (.., 3) where each group rests under gravity, the unbalance on the drum axis."""
        g = self.g
        shape = self.mu.shape + (3,)
        if not g.gravity:
            return np.zeros(shape)
        grav = np.array([0.0, -G])

        def residual(q):
            q = q.reshape(shape)
            c, th = q[..., :2], q[..., 2] if g.roll else np.zeros(self.mu.shape)
            cos, sin = np.cos(th)[..., None], np.sin(th)[..., None]
            ox, oz = self.poff[..., 0], self.poff[..., 1]
            mx, mz = cos * ox - sin * oz, sin * ox + cos * oz
            force = self.total[..., None] * grav
            torque = (mx * self.pm * grav[1] - mz * self.pm * grav[0]).sum(axis=-1)
            tension, u, p = self.element_forces(c, th, np.zeros_like(c), np.zeros_like(th), moving=False,
                                                s=np.zeros(self.mu.shape + (self.ns,)))
            f = tension[..., None] * u
            force = force + f.sum(axis=-2)
            r = p - c[..., None, :]
            torque = torque + (r[..., 0] * f[..., 1] - r[..., 1] * f[..., 0]).sum(axis=-1)
            out = np.concatenate([force, (torque if g.roll else q[..., 2])[..., None]], axis=-1)
            return out.ravel()

        q, info, ok, msg = fsolve(residual, np.zeros(shape).ravel(), full_output=True, xtol=1e-13)
        assert ok == 1, msg
        return q.reshape(shape)


def _solve(sys_: System, y0, t_eval, method, rtol, atol) -> np.ndarray:
    """The state (.., nstate, len(t_eval)) at t_eval, integrated piecewise between the control's
    switching times."""
    t_end = float(t_eval[-1])
    edges = [0.0] + (sys_.g.control.switches(sys_.profile, t_end) if sys_.ns else []) + [t_end]
    y = np.asarray(y0, float).ravel()
    out = np.empty((y.size, len(t_eval)))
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
    return out.reshape(sys_.mu.shape + (sys_.nstate, len(t_eval)))


def reference(group: Group | list[Group], profile, t_eval, rtol=1e-10, atol=1e-13, v_eps=1e-3, method=None,
              states=False):
    """x, z (m, from the rest pose), theta (rad) and the dynamic cabinet force (hor, ver-downward);
    states=True adds the controlled dampers' states s (n_controlled, len(t_eval)).

    Given a list of Groups of one structure, they are integrated together (System) and the answer is
    a list of those tuples, one per group."""
    sys_ = System(group, profile, v_eps)
    q0 = sys_.rest_pose()
    y0 = np.zeros(sys_.mu.shape + (sys_.nstate,))
    y0[..., :3] = q0
    friction = sys_.friction.any()
    t_eval = np.asarray(t_eval, float)
    y = _solve(sys_, y0, t_eval, method or ("LSODA" if friction else "DOP853"), rtol, atol)
    y = np.moveaxis(y, -1, 0)  # (time, .., nstate)
    x, z, th, vx, vz, w = np.moveaxis(y[..., :6], -1, 0)
    s = y[..., 7:]
    tension, u, _ = sys_.element_forces(y[..., 0:2], th, y[..., 3:5], w, s=s)
    f = -(tension[..., None] * u).sum(axis=-2)  # on the cabinet: towards the tub
    tension, u, _ = sys_.element_forces(q0[..., :2], q0[..., 2], np.zeros_like(q0[..., :2]),
                                        np.zeros_like(q0[..., 2]), False, s=np.zeros(sys_.s.shape))
    f = f - (-(tension[..., None] * u).sum(axis=-2))  # the dynamic part (the weight the springs carry at rest is taken out)
    out = (x - q0[..., 0], z - q0[..., 1], th - q0[..., 2], f[..., 0], -f[..., 1])  # each (time, ..)
    s = np.moveaxis(s, 0, -1)  # (.., ns, time)
    if sys_.batch is None:
        return out + (s,) if states else out
    return [tuple(a[:, i] for a in out) + ((s[i],) if states else ()) for i in range(sys_.batch)]


def reference_metrics(design, machine, profile, windows=None, dt=0.0005, group: Group | None = None, **kw):
    """The twin's metric definitions applied to the reference trajectory (sampled at dt)."""
    return reference_metrics_batch([design], [machine], profile, windows, dt,
                                   None if group is None else [group], **kw)[0]


def reference_metrics_batch(designs, machines, profile, windows=None, dt=0.0005, groups=None, **kw):
    """reference_metrics of each (design, machine) pair (paper_group unless groups are given), the
    groups integrated together (System): one solve_ivp for all of them."""
    from twin.core.metrics import compute_metrics
    from twin.sim.simulation import Trajectory

    groups = groups or [paper_group(d, m) for d, m in zip(designs, machines)]
    t = np.arange(int(round(profile.duration_s / dt)) + 1) * dt
    runs = reference(groups if len(groups) > 1 else groups[0], profile, t, **kw)
    out = []
    for design, machine, group, (x, z, _, f_hor, f_ver) in zip(designs, machines, groups,
                                                                runs if len(groups) > 1 else [runs]):
        zeros = np.zeros_like(t)
        traj = Trajectory(design=design, machine=machine, profile=profile, t=t, x=x, z=z, angle=zeros,
                          spin=profile.omega(t), spin_command=profile.omega(t), acc=np.zeros((t.size, 3)),
                          tension=np.zeros((t.size, len(group.elements))), force=np.stack([f_hor, -f_ver], axis=1))
        out.append(compute_metrics(traj, windows))
    return out
