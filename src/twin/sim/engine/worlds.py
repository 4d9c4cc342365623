"""Many washers in one MjModel: attached under name prefixes, with the index maps that copy one
design's compiled values into its world's slots."""

from __future__ import annotations

import copy
import threading
from collections import defaultdict
from collections.abc import Sequence
from typing import Protocol

import mujoco
import numpy as np

from twin.model.design_table import COPIED
from twin.sim.engine.trim import AT_DOF, FULL
from twin.sim.options import options_into


class Source(Protocol):
    """What the worlds take from a base (twin.sim.engine.base.Base): its spec and compiled model,
    its kind (plain, constraints, contacts) and the disable flags its designs run with."""

    spec: mujoco.MjSpec
    model: mujoco.MjModel
    kind: str
    flags: int


def _copy_settings(src, dst) -> None:
    for a in dir(src):
        if a.startswith("_") or callable(getattr(src, a)):
            continue
        try:
            setattr(dst, a, getattr(src, a))
        except (AttributeError, TypeError, ValueError):
            pass  # read-only (the Worlds check below catches anything that matters)


class Worlds:
    """n washers of a base in one MjModel (prefixes w0_, w1_, ...), and where each world's parts are."""

    def __init__(self, base: Source, n: int):
        parent = mujoco.MjSpec()
        _copy_settings(base.spec.compiler, parent.compiler)
        _copy_settings(base.spec.option, parent.option)
        for i in range(n):
            child = base.spec.copy()
            if base.kind == "contacts":  # world i collides only with itself
                for g in child.geoms:
                    if g.contype or g.conaffinity:
                        g.contype = g.conaffinity = 1 << i
            parent.attach(child, prefix=f"w{i}_", frame=parent.worldbody.add_frame())
        self.n, self.base = n, base
        self.model = m = parent.compile()
        self._flags(m)
        self.data = mujoco.MjData(m)  # scratch for setConst and initial states (under lock)
        self.lock = threading.Lock()
        self._map(base.model, m, n)
        self._check(base.model)

    def _map(self, s: mujoco.MjModel, m: mujoco.MjModel, n: int) -> None:
        """Index arrays (n, count): world i's copy of each object of the single-washer model."""
        nb = s.nbody - 1
        self.body = np.array([[0] + [1 + i * nb + b for b in range(nb)] for i in range(n)], dtype=int)
        self.tendon = np.array([[i * s.ntendon + t for t in range(s.ntendon)] for i in range(n)], dtype=int)
        self.actuator = np.array([[i * s.nu + a for a in range(s.nu)] for i in range(n)], dtype=int)
        self.sensor = np.array([[i * s.nsensor + k for k in range(s.nsensor)] for i in range(n)], dtype=int)
        self.joint = np.array([_by_body(s.jnt_bodyid, m.jnt_bodyid, self.body[i], i, s.jnt_bodyid)
                               for i in range(n)], dtype=int).reshape(n, s.njnt)
        self.geom = np.array([_by_body(s.geom_bodyid, m.geom_bodyid, self.body[i], i, s.geom_bodyid)
                              for i in range(n)], dtype=int).reshape(n, s.ngeom)
        self.site = np.array([_by_body(s.site_bodyid, m.site_bodyid, self.body[i], i, s.site_bodyid)
                              for i in range(n)], dtype=int).reshape(n, s.nsite)
        self.qpos = np.array([_ranges(s.jnt_qposadr, m.jnt_qposadr[self.joint[i]], _sizes(s, "q")) for i in range(n)],
                             dtype=int).reshape(n, s.nq)
        self.dof = np.array([_ranges(s.jnt_dofadr, m.jnt_dofadr[self.joint[i]], _sizes(s, "v")) for i in range(n)],
                            dtype=int).reshape(n, s.nv)
        self.act = np.array([[m.actuator_actadr[self.actuator[i][a]] + k for a in range(s.nu)
                              for k in range(s.actuator_actnum[a])] for i in range(n)], dtype=int).reshape(n, s.na)
        self.sensordata = np.array([[m.sensor_adr[self.sensor[i][k]] + j for k in range(s.nsensor)
                                     for j in range(s.sensor_dim[k])] for i in range(n)], dtype=int).reshape(n, s.nsensordata)
        self.blocks = np.array_equal(self.sensordata, np.arange(self.sensordata.size).reshape(self.sensordata.shape))
        self.state = np.concatenate([np.zeros((n, 1), int), 1 + self.qpos, 1 + m.nq + self.dof,
                                     1 + m.nq + m.nv + self.act], axis=1)

    def _check(self, s: mujoco.MjModel) -> None:
        """Every world must be the base washer: names (prefixed) and values, object by object."""
        m = self.model
        kinds = [("body", self.body[:, 1:], np.arange(1, s.nbody)), ("joint", self.joint, np.arange(s.njnt)),
                 ("geom", self.geom, np.arange(s.ngeom)), ("site", self.site, np.arange(s.nsite)),
                 ("tendon", self.tendon, np.arange(s.ntendon)), ("actuator", self.actuator, np.arange(s.nu)),
                 ("sensor", self.sensor, np.arange(s.nsensor))]
        sizes = {"body": m.nbody - 1, "joint": m.njnt, "geom": m.ngeom, "site": m.nsite, "tendon": m.ntendon,
                 "actuator": m.nu, "sensor": m.nsensor}
        for kind, ids, own in kinds:
            if len(np.unique(ids)) != ids.size or (kind != "geom" and kind != "site" and ids.size != sizes[kind]):
                raise ModelMismatch(f"{kind}s of the worlds do not map one to one")
            for i in range(self.n):
                for a, b in zip(own, ids[i]):
                    name = getattr(s, kind)(int(a)).name
                    if name and getattr(m, kind)(int(b)).name != f"w{i}_{name}":
                        raise ModelMismatch(f"world {i}'s {kind} {name!r} is not where expected")
        for field, ids in (("body_mass", self.body[:, 1:]), ("body_pos", self.body[:, 1:]),
                           ("body_inertia", self.body[:, 1:]), ("body_subtreemass", self.body[:, 1:]),
                           ("jnt_axis", self.joint), ("dof_damping", self.dof), ("site_pos", self.site),
                           ("geom_size", self.geom), ("geom_friction", self.geom),
                           ("tendon_stiffness", self.tendon), ("tendon_lengthspring", self.tendon),
                           ("actuator_gainprm", self.actuator), ("qpos0", self.qpos), ("dof_M0", self.dof)):
            own = getattr(s, field)[1:] if field.startswith("body_") else getattr(s, field)
            if not np.array_equal(getattr(m, field)[ids], np.broadcast_to(own, ids.shape + own.shape[1:])):
                raise ModelMismatch(f"the worlds' {field} differ from the single washer's")

    def load(self, models: Sequence[mujoco.MjModel]) -> mujoco.MjModel:
        """A copy of the many-world model with each design's values in its world (world i: models[i])
        and the constants derived from them."""
        m = copy.copy(self.model)
        for field, per in COPIED.items():  # every field a design may write (the design table)
            if per is not None:
                getattr(m, field)[getattr(self, per)] = np.array([getattr(x, field) for x in models])
        mujoco.mj_setConst(m, self.data)
        self._flags(m)
        return m

    def _flags(self, m: mujoco.MjModel) -> None:
        """The base's options (the solver skipped where nothing can make a constraint), and MuJoCo's
        auto-reset off: a world that blows up stops its model instead of resetting its neighbours."""
        m.opt.disableflags = self.base.flags
        options_into(m)
        m.opt.disableflags |= int(mujoco.mjtDisableBit.mjDSBL_AUTORESET)

    def initial_state(self, model: mujoco.MjModel, poses) -> np.ndarray:
        """The full physics state at rest: qpos0, each world moved to its rest pose where it has one."""
        mujoco.mj_resetData(model, self.data)
        for i, pose in enumerate(poses):
            if pose is not None:
                self.data.qpos[self.qpos[i]] = pose
        out = np.empty(mujoco.mj_stateSize(model, FULL))
        mujoco.mj_getState(model, self.data, out, FULL)
        return out

    def sensors(self, sens: np.ndarray, n: int, out: np.ndarray) -> np.ndarray:
        """out (n, nstep, nsensordata): the first n worlds' sensors from one model's (nstep, all)
        sensordata, world by world (contiguous: the post-processing's speed)."""
        if self.blocks:  # worlds' sensors lie in blocks, in order
            worlds = sens.reshape(sens.shape[0], self.n, -1)[:, :n]
        else:
            worlds = sens[:, self.sensordata[:n]]
        np.copyto(out, np.transpose(worlds, (1, 0, 2)))
        return out

    def states(self, state: np.ndarray, n: int, out: np.ndarray) -> np.ndarray:
        """out (n, nstep, nstate of one washer): the first n worlds' states, world by world."""
        np.copyto(out, np.transpose(state[:, self.state[:n]], (1, 0, 2)))
        return out

    def named(self, warnings: list[str], n: int) -> set[int]:
        """The worlds (of the first n) whose DOFs MuJoCo's instability warnings name."""
        out = set()
        for text in warnings:
            hit = AT_DOF.search(text)
            if hit:
                worlds = np.flatnonzero((self.dof == int(hit.group(1))).any(axis=1))
                out |= {int(w) for w in worlds if w < n}
        return out


class ModelMismatch(Exception):
    """The many-world model does not hold copies of the single washer as expected."""


def _by_body(single_body, many_body, body_map, world, counts_from) -> list[int]:
    """Map objects listed per body (geoms, sites, joints): the k-th object of body b in the single
    model is the k-th of body_map[b] in the many-world one (on the world body: after the earlier
    worlds' objects)."""
    slots: dict[tuple[int, int], int] = {}
    seen: dict[int, int] = defaultdict(int)
    for o, b in enumerate(many_body):
        slots[int(b), seen[int(b)]] = o
        seen[int(b)] += 1
    on_world = int(np.sum(np.asarray(counts_from) == 0))
    out, mine = [], defaultdict(int)
    for b in single_body:
        k = mine[int(b)]
        mine[int(b)] += 1
        key = (int(body_map[int(b)]), k + (world * on_world if int(b) == 0 else 0))
        if key not in slots:
            raise ModelMismatch("an object of a world is missing")
        out.append(slots[key])
    return out


def _sizes(model: mujoco.MjModel, which: str) -> list[int]:
    free, ball = int(mujoco.mjtJoint.mjJNT_FREE), int(mujoco.mjtJoint.mjJNT_BALL)
    q = {free: 7, ball: 4}
    v = {free: 6, ball: 3}
    return [(q if which == "q" else v).get(int(t), 1) for t in model.jnt_type]


def _ranges(single_adr, many_adr, sizes) -> list[int]:
    """qpos (or dof) indices of a world: each joint's block moved to its many-world address, in the
    single model's order."""
    n = sum(sizes)
    out = [0] * n
    for a, b, k in zip(single_adr, many_adr, sizes):
        for j in range(k):
            out[int(a) + j] = int(b) + j
    return out
