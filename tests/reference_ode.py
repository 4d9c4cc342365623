"""Independent reference: the planar suspension equations, integrated by scipy's solve_ivp.

It shares no code with twin's MuJoCo path except the design/machine/profile dataclasses that carry
the numbers. The oscillation group is a planar rigid body at its reference point c (the drum axis)
that translates in x, z and, optionally, rolls by theta about the drum axis; it carries point
masses with their own inertia (tub, motor, counterweight, drum), the drum's spin inertia and the
unbalance, a point mass on the drum at psi = theta + beta(t) + beta0 (beta prescribed by the spin
profile: PAPER.md section 1's Newtonian unbalance). Elements join a site on the group to a fixed
anchor: tension k (l - l0) + c dl/dt + F tanh((dl/dt) / v_eps) (ideal Coulomb friction for
v_eps -> 0) along the element. Newton-Euler about c gives a 3x3 (2x2 without roll) linear system
for (x'', z'', theta'') at every instant.

The paper's model (`paper_group`) is the special case: one 40 kg point mass, four elements
mirrored, no roll, no friction, gravity off (rest lengths = drawn lengths).
"""

from __future__ import annotations

import dataclasses
import math

import numpy as np
from scipy.integrate import solve_ivp
from scipy.optimize import fsolve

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

    @property
    def total(self) -> float:
        return sum(p.m for p in self.masses) + self.mu


def paper_group(design, machine) -> Group:
    """The paper's planar model (PAPER.md section 1) for a design of the six and a Machine."""
    els = []
    for sx in (+1, -1):
        els.append(Element((0.0, 0.0), (sx * design.xs, design.zs), k=design.k))
    for sx in (+1, -1):
        els.append(Element((0.0, 0.0), (sx * design.xd, -design.zd), c=design.c))
    return Group((Mass(machine.group_mass_kg - machine.unbalance_mass_kg),), tuple(els),
                 machine.unbalance_mass_kg, machine.unbalance_radius_m, machine.unbalance_angle_rad)


def _rot(a: float) -> np.ndarray:
    c, s = math.cos(a), math.sin(a)
    return np.array([[c, -s], [s, c]])


def _perp(d: np.ndarray) -> np.ndarray:
    return np.array([-d[1], d[0]])


def _cross(a: np.ndarray, b: np.ndarray) -> float:
    return float(a[0] * b[1] - a[1] * b[0])


class System:
    """The equations of a Group under a spin profile; state (x, z, theta, vx, vz, omega_theta, beta)."""

    def __init__(self, group: Group, profile, v_eps: float = 1e-3):
        self.g, self.profile, self.v_eps = group, profile, v_eps
        self.anchors = [np.array(e.site) + np.array(e.vector) for e in group.elements]
        self.rest = [e.rest if e.rest is not None else math.hypot(*e.vector) for e in group.elements]

    def element_forces(self, c, th, v, w, moving=True):
        """Per element: tension (N), unit vector towards the anchor, attachment point (world)."""
        out = []
        R = _rot(th)
        for e, a, l0 in zip(self.g.elements, self.anchors, self.rest):
            p = c + R @ np.array(e.site)
            d = a - p
            length = float(np.hypot(*d))
            u = d / length
            pdot = v + w * _perp(p - c)
            rate = -float(u @ pdot)
            t = e.k * (length - l0) + e.c * rate
            if moving and e.friction:
                t += e.friction * math.tanh(rate / self.v_eps)
            out.append((t, u, p))
        return out

    def accelerations(self, state, t):
        g = self.g
        x, z, th, vx, vz, w, beta = state
        c, v = np.array([x, z]), np.array([vx, vz])
        om, dom = float(self.profile.omega(t)), float(self.profile.domega(t))
        grav = np.array([0.0, -G]) if g.gravity else np.zeros(2)
        R = _rot(th)
        # point masses: (m, d = p - c, angular rate, extra angular acceleration beyond theta'')
        pts = [(p.m, R @ np.array([p.x, p.z]), w, 0.0) for p in g.masses]
        psi = th + beta + g.beta0
        pts.append((g.mu, _rot(psi) @ np.array([g.r, 0.0]), w + om, dom))
        force, torque = np.zeros(2), 0.0
        for tension, u, p in self.element_forces(c, th, v, w):
            force += tension * u
            torque += _cross(p - c, tension * u)
        A = np.zeros((3, 3))
        b = np.zeros(3)
        b[:2] = force
        b[2] = torque
        inertia = sum(p.iyy for p in g.masses) + g.drum_iyy
        for m, d, rate, extra in pts:
            jd = _perp(d)
            A[0, 0] += m
            A[1, 1] += m
            A[0:2, 2] += m * jd
            A[2, 0] += -m * d[1]
            A[2, 1] += m * d[0]
            A[2, 2] += m * float(d @ d)
            known = extra * jd - rate * rate * d  # the acceleration terms not multiplied by unknowns
            b[:2] += m * grav - m * known
            b[2] += _cross(d, m * grav) - _cross(d, m * known)
        A[2, 2] += inertia
        b[2] -= g.drum_iyy * dom
        if not g.roll:
            return np.append(np.linalg.solve(A[:2, :2], b[:2]), 0.0)
        return np.linalg.solve(A, b)

    def rhs(self, t, y):
        acc = self.accelerations(y, t)
        return [y[3], y[4], y[5], acc[0], acc[1], acc[2], float(self.profile.omega(t))]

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
            for tension, u, p in self.element_forces(c, th, np.zeros(2), 0.0, moving=False):
                force = force + tension * u
                torque += _cross(p - c, tension * u)
            return [force[0], force[1], torque if g.roll else q[2]]

        q, info, ok, msg = fsolve(residual, np.zeros(3), full_output=True, xtol=1e-13)
        assert ok == 1, msg
        return q


def reference(group: Group, profile, t_eval, rtol=1e-10, atol=1e-13, v_eps=1e-3, method=None):
    """x, z (m, from the rest pose), theta (rad) and the dynamic cabinet force (hor, ver-downward)."""
    sys_ = System(group, profile, v_eps)
    q0 = sys_.rest_pose()
    y0 = [q0[0], q0[1], q0[2], 0.0, 0.0, 0.0, 0.0]
    friction = any(e.friction for e in group.elements)
    sol = solve_ivp(sys_.rhs, (0.0, float(t_eval[-1])), y0, method=method or ("LSODA" if friction else "DOP853"),
                    t_eval=t_eval, rtol=rtol, atol=atol)
    assert sol.success, sol.message
    x, z, th, vx, vz, w, _ = sol.y
    f = np.zeros((len(t_eval), 2))
    for i in range(len(t_eval)):
        els = sys_.element_forces(np.array([x[i], z[i]]), th[i], np.array([vx[i], vz[i]]), w[i])
        f[i] = -sum(tension * u for tension, u, _ in els)  # on the cabinet: towards the tub
    static = -sum(tension * u for tension, u, _ in sys_.element_forces(q0[:2], q0[2], np.zeros(2), 0.0, False))
    f = f - static  # the dynamic part (the weight the springs carry at rest is taken out)
    return x - q0[0], z - q0[1], th - q0[2], f[:, 0], -f[:, 1]


def reference_metrics(design, machine, profile, windows=None, dt=0.0005, group: Group | None = None, **kw):
    """The twin's metric definitions applied to the reference trajectory (sampled at dt)."""
    from twin.metrics import compute_metrics
    from twin.simulation import Trajectory

    group = group or paper_group(design, machine)
    t = np.arange(int(round(profile.duration_s / dt)) + 1) * dt
    x, z, _, f_hor, f_ver = reference(group, profile, t, **kw)
    zeros = np.zeros_like(t)
    traj = Trajectory(design=design, machine=machine, profile=profile, t=t, x=x, z=z, angle=zeros,
                      spin=profile.omega(t), spin_command=profile.omega(t), acc=np.zeros((t.size, 3)),
                      tension=np.zeros((t.size, len(group.elements))), force=np.stack([f_hor, -f_ver], axis=1))
    return compute_metrics(traj, windows)
