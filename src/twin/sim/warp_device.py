"""One model under one set of run options on the device: nworld worlds of MuJoCo Warp, the designs
written into them by kernels, stepped with the spin command and the dampers' schedule computed on
the device, and measured (or recorded) as they run.

A batch arrives as a designs x columns array of the values the design table places
(twin.model.writer.edit_arrays, flattened by DesignTable.columns): `scatter` puts each column into
its batched field, mjw.reset_data starts every world from its own qpos0, mjw.set_const derives the
constants (mj_setConst's), and `carry` gives the springs their weight-carrying rest lengths and
reads the drum's spin inertia, all there. `compare` reads back the fields of a few worlds against
the C engine's compiled models of the same designs.
"""

from __future__ import annotations

import copy
import weakref

import mujoco
import numpy as np

from twin.core import names
from twin.core.errors import ModelError
from twin.model import statics
from twin.model.design_table import DesignTable
from twin.model.twin_model import TwinModel
from twin.model.writer import group_ids
from twin.sim import warp_layout as L
from twin.sim.engine import base as writer
from twin.sim.engine.trim import HUGE_STATE
from twin.sim.options import SimOptions, options_into
from twin.sim.rollout import SETTLE_S, Servo

# Steps in one captured graph: on a GPU 16 (fewer launches); on the CPU 1 (a capture there costs
# seconds, a replay's launch microseconds against a step's ~0.2 ms).
STEPS_PER_GRAPH = {"cpu": 1, "cuda": 16}
MAX_TABLE_POINTS = 4096  # the points of every table profile in one batch
# MJWarp overflows that make a run untrustworthy (the solver's iteration limits are not: MuJoCo's C
# engine stops there too, silently).
UNTRUSTED = ("NEFC", "NJMAX_NNZ", "BROADPHASE", "NARROWPHASE", "CCD", "HFIELD", "CONTACT_MATCH", "NVMAX",
             "EPA_HORIZON")
# The read-back of a sampled world: a field the device holds must be the C engine's to this
# (float32 storage, constants derived in float32 on the device).
READ_BACK_RTOL = 1e-4
READ_BACK_ATOL = 1e-6
# The drum angle is wrapped after every step; scripts/gpu_bench.py --wrap-study turns this off to
# measure what the wrap buys (nothing else should).
WRAP_DRUM = True


def modules():
    """(warp, mujoco_warp), or the one-line error saying how to get them."""
    from twin.core.errors import InputError

    try:
        import warp as wp

        # before mujoco_warp initialises Warp: no banner, no kernel-load lines
        wp.config.log_level = getattr(wp, "LOG_WARNING", 30)
        import mujoco_warp as mjw
    except ImportError as e:
        raise InputError(f"the warp engine needs MuJoCo Warp and Warp ({e}); install them with "
                         "pip install -e '.[gpu]'") from None
    return wp, mjw


def device() -> str:
    """The device the warp engine runs on: the first CUDA device, else the CPU."""
    wp, _ = modules()
    return "cuda:0" if wp.is_cuda_available() else "cpu"


def mjwarp_fields() -> dict[str, bool]:
    """MJWarp's Model array fields: name -> batchable (its spec starts with a world axis)."""
    import dataclasses as dc

    from mujoco_warp._src import types, warp_util

    return {f.name: getattr(f.type, "shape", ("",))[:1] == ("*",)
            for f in dc.fields(types.Model) if warp_util.is_array_spec(f.type)}


def refuse_limits(twin: TwinModel, model: mujoco.MjModel) -> None:
    """ModelError, naming it, for a model beyond what the device's kernels hold: springs carrying
    the weight with a nonlinear stiffness (stiffnesspoly), a tub of more than 6 DOFs, more than 8
    elements or more than L.MAXFEET feet."""
    c = twin.contract
    where = f"the warp engine cannot run {twin.where} exactly"
    if c.rest_length == "equilibrium" and any(np.any(model.tendon_stiffnesspoly[model.tendon(e.name).id])
                                              for e in c.elements):
        raise ModelError(f"{where}: it carries the group's weight with linear springs, and a spring here has "
                         "stiffnesspoly; run it with `engine='worlds'`")
    tub = model.body(c.tub).id
    if len(statics.tub_dofs(model, tub)) > 6 or len(c.elements) > 8 or len(c.feet) > L.MAXFEET:
        raise ModelError(f"{where}: its kernels hold a tub of at most 6 DOFs on at most 8 elements and at most "
                         f"{L.MAXFEET} feet; run it with `engine='worlds'`")


def _shape(arr) -> tuple:
    """A warp array's shape with its vector type's length (numpy's view of it)."""
    length = getattr(arr.dtype, "_length_", 1)
    return tuple(arr.shape) + ((length,) if length > 1 else ())


def _view(wp, arr):
    """A (nworld, entries) float32 view of a batched MJWarp field (vector types flattened)."""
    per = int(np.prod(arr.shape[1:], dtype=int)) * getattr(arr.dtype, "_length_", 1)
    return wp.array(ptr=arr.ptr, dtype=wp.float32, shape=(arr.shape[0], per), device=arr.device, copy=False)


class Device:
    """nworld worlds of one model under one set of run options, each batch nstep steps long.

    reductions: the measures to take (twin.sim.warp_measures.plan), or None to record every step's
    sensors (a full trajectory). shared: the batch's one value of each field MJWarp shares between
    worlds. keys: the design-table keys with their per-design shapes, in the columns' order."""

    def __init__(self, twin: TwinModel, options: SimOptions, detail: str, nstep: int, nworld: int,
                 shared: dict[str, np.ndarray], batched: list[str], keys: tuple, reductions, slots):
        wp, mjw = modules()
        self.wp, self.mjw = wp, mjw
        # a proxy: the device cache is keyed weakly by the model, so a device must not keep it alive
        self.twin, self.options, self.detail, self.nstep, self.nworld = weakref.proxy(twin), options, detail, nstep, nworld
        self.base = base = writer.base_for(twin, options, detail, twin.design, twin.machine)
        c = twin.contract
        m = base.model
        drum = m.joint(c.drum_joint).id
        if m.jnt_limited[drum] or m.jnt_stiffness[drum] or int(m.jnt_type[drum]) != int(mujoco.mjtJoint.mjJNT_HINGE):
            raise ModelError(f"the warp engine wraps the drum angle each step, which joint {c.drum_joint!r} forbids "
                             "(it must be a free-turning hinge: no range, no stiffness)")
        self.drum_qpos = int(m.jnt_qposadr[drum])
        self.drum_dof = int(m.jnt_dofadr[drum])
        self.angle = m.sensor(names.SENSOR_DRUM_ANGLE)
        if int(self.angle.type[0]) != int(mujoco.mjtSensor.mjSENS_JOINTPOS) or int(self.angle.objid[0]) != drum:
            raise ModelError(f"the warp engine needs sensor {names.SENSOR_DRUM_ANGLE!r} to be the jointpos of "
                             f"{c.drum_joint!r} (it puts the wrapped turns back into it)")
        servo = Servo.of(m, c.spin_actuator, c.drum_joint)  # a velocity servo, or InputError
        self.spin = m.actuator(c.spin_actuator).id
        self.kv, self.gear = servo.kv, servo.gear
        self.batched, self.keys, self.reductions, self.slots = batched, keys, reductions, slots
        self.shared = tuple(shared)
        self.device = device()
        self.template = self._template(shared)
        self.table = DesignTable(self.base.model)  # indices as the template's, values as the designs start
        t = self.template
        with wp.ScopedDevice(self.device):
            try:
                self.m = mjw.put_model(t, batch_sizes={f: nworld for f in batched})
            except (NotImplementedError, ValueError) as e:
                raise ModelError(f"the warp engine cannot run this model exactly: {e}") from None
            self.m.opt.warn_overflow = 0  # no kernel printing (stdout carries JSON): the flags are read after
            for flag, field in (("has_tendon_stiffness", "tendon_stiffness"), ("has_tendon_damping", "tendon_damping")):
                if field in batched and hasattr(self.m, flag):
                    setattr(self.m, flag, True)  # put_model looks at world 0 only
            for f in batched:  # the base's values (the template switched friction on for put_model's sizes)
                arr = getattr(self.m, f)
                arr.assign(np.repeat(getattr(base.model, f)[None], arr.shape[0], axis=0).astype(
                    np.int32 if arr.dtype == wp.int32 else np.float32).reshape(_shape(arr)))
            self.d = mjw.make_data(t, nworld=nworld)
            plan, self.ncol = self.table.columns(keys, batched)
            self.values = wp.zeros((nworld, max(1, self.ncol)), dtype=wp.float32)
            self.scatters = [(_view(wp, getattr(self.m, f)), wp.array(o.astype(np.int32)), wp.array(cl.astype(np.int32)))
                             for f, (o, cl) in plan.items()]
            self.step_no = wp.zeros(1, dtype=wp.int32)
            self.turns = wp.zeros(nworld, dtype=wp.int32)
            self.bad = wp.zeros(nworld, dtype=wp.int32)
            self.inertia = wp.zeros(nworld, dtype=wp.float64)
            self.fault = wp.zeros((nworld, 3), dtype=wp.float64)
            self.profile = wp.zeros((nworld, L.NPROFILE), dtype=wp.float64)
            self.points = wp.zeros((MAX_TABLE_POINTS, 2), dtype=wp.float64)
            self.schedule = wp.zeros((nworld, 2), dtype=wp.float64)
            self.params = wp.zeros((nworld, L.NPARAMS), dtype=wp.float64)
            dampers = [m.actuator(x).id for x in (c.control.actuators if c.control is not None else ())]
            self.dampers = wp.array(np.array(dampers, np.int32), dtype=wp.int32)
            self._carry_inputs(c)
            from twin.sim import warp_kernels as k

            self.k = k
            if reductions is not None:
                self._measure_arrays()
            else:
                self.hist = wp.zeros((nworld, nstep, m.nsensordata), dtype=wp.float32)
                self.turns_hist = wp.zeros((nworld, nstep), dtype=wp.int32)
            self.per_graph = STEPS_PER_GRAPH["cpu" if self.device == "cpu" else "cuda"]
            self.graphs = {n: self._capture(n) for n in sorted({self.per_graph, 1})}
            self.settle_graph = self._capture_settle() if c.cabinet_free else None
            with wp.ScopedCapture(device=self.device) as cap:  # replayed: mjw.reset_data rebuilds its kernels
                mjw.reset_data(self.m, self.d)
            self.reset_graph = cap.graph

    # -- the model --------------------------------------------------------------------------------------------
    def _template(self, shared: dict[str, np.ndarray]) -> mujoco.MjModel:
        """The host model put_model reads: the base with the batch's values of the fields MJWarp
        shares, every friction loss a design may switch on switched on (MJWarp sizes its constraint
        rows from it), and the options a design needs."""
        t = copy.copy(self.base.model)
        for f, value in shared.items():
            getattr(t, f)[...] = value
        for f in ("tendon_frictionloss", "dof_frictionloss"):
            if f in self.batched:
                getattr(t, f)[:] = np.maximum(getattr(t, f), 1.0)
        t.opt.disableflags = self.base.flags  # as the writer does: the solver on where friction may be
        options_into(t)
        return t

    def _carry_inputs(self, c) -> None:
        wp, t = self.wp, self.template
        tub, group, ub, drum = group_ids(t, c)
        self.carries = c.rest_length == "equilibrium" and bool(np.any(t.opt.gravity))
        dofs = statics.tub_dofs(t, tub)
        auto = [i for i in self.base.auto_length]
        self.carry_args = dict(
            group=wp.array(np.array(group, np.int32)), unbalance=int(ub), drum=int(drum),
            dofs=wp.array(np.array(dofs, np.int32)), elements=wp.array(np.array([t.tendon(e.name).id for e in c.elements], np.int32)),
            auto=wp.array(np.array(auto, np.int32), dtype=wp.int32),
            drum_diag=int(t.M_rowadr[self.drum_dof] + t.M_rownnz[self.drum_dof] - 1),
            gravity=wp.vec3d(*(float(g) for g in t.opt.gravity)), weight=int(self.carries))

    def _measure_arrays(self) -> None:
        wp, nworld, red = self.wp, self.nworld, self.reductions
        s = self.slots
        self.red = {"signal": np.array([r.signal for r in red], np.int32), "kind": np.array([r.kind for r in red], np.int32),
                    "sign": np.array([r.sign for r in red], np.float64),
                    "start": np.array([r.start for r in red], np.int32), "stop": np.array([r.stop for r in red], np.int32),
                    "stride": np.array([r.stride for r in red], np.int32)}
        self.red_dev = {k: wp.array(v) for k, v in self.red.items()}
        self.adr = wp.array(s.adr)
        self.group = wp.array(s.group.astype(np.int32).reshape(-1, 6))
        self.feet = wp.array(s.feet.astype(np.int32).reshape(-1, 2))
        self.foot_radius = wp.array(s.foot_radius.astype(np.float64), dtype=wp.float64)
        self.sig = wp.zeros((nworld, L.NSIGNALS), dtype=wp.float64)
        self.first = wp.zeros((nworld, L.NFIRST), dtype=wp.float64)
        self.acc = wp.zeros((nworld, len(red), L.NSTATE), dtype=wp.float64)
        self.out = wp.zeros((nworld, len(red)), dtype=wp.float64)

    def _capture(self, steps: int):
        wp, mjw, k = self.wp, self.mjw, self.k
        dt = float(self.template.opt.timestep)
        gravity = wp.vec3d(*(float(g) for g in self.template.opt.gravity))
        with wp.ScopedCapture(device=self.device) as cap:
            for _ in range(steps):
                wp.launch(k.control, self.nworld,
                          inputs=[self.step_no, dt, self.profile, self.points, self.inertia, self.gear, self.kv,
                                  self.spin, self.schedule, self.dampers], outputs=[self.d.ctrl])
                mjw.step(self.m, self.d)
                if self.reductions is not None:
                    r = self.red_dev
                    wp.launch(k.measure, self.nworld,
                              inputs=[self.step_no, dt, self.d.sensordata, self.adr, self.group, self.feet,
                                      self.foot_radius, self.m.body_mass, self.m.body_inertia, self.m.body_iquat,
                                      gravity, self.params, self.profile, self.points, r["signal"], r["kind"],
                                      r["sign"], r["start"], r["stop"], r["stride"]],
                              outputs=[self.first, self.sig, self.acc, self.bad])
                else:
                    wp.launch(k.record, self.nworld, inputs=[self.step_no, self.d.sensordata, self.turns],
                              outputs=[self.hist, self.turns_hist])
                wp.launch(k.wrap, self.nworld,
                          inputs=[self.drum_qpos, int(WRAP_DRUM), float(HUGE_STATE), self.d.qpos, self.d.qvel],
                          outputs=[self.turns, self.bad])
                wp.launch(k.tick, 1, inputs=[self.step_no])
        return cap.graph

    def _capture_settle(self):
        with self.wp.ScopedCapture(device=self.device) as cap:
            self.mjw.step(self.m, self.d)  # ctrl stays zero: the drum still while the feet find the floor
        return cap.graph

    # -- a batch ------------------------------------------------------------------------------------------------
    def load(self, values: np.ndarray, profile: np.ndarray, points: np.ndarray, schedule: np.ndarray,
             params: np.ndarray, poses) -> None:
        """A batch of n designs (values: n x columns; worlds past n repeat the last) into the worlds:
        fields written, constants derived, weight carried, every world at rest at its own qpos0 (or
        its pose: poses[i] not None), the profiles (n x NPROFILE, their table points) and the
        dampers' schedules (n x (on_rpm, off_rpm)) and machine parameters in place."""
        wp, mjw, k = self.wp, self.mjw, self.k
        self.n = n = len(values)
        pad = self.nworld - n

        def padded(rows: np.ndarray, dtype) -> np.ndarray:
            return np.concatenate([rows, np.repeat(rows[-1:], pad, axis=0)]).astype(dtype)

        if len(points) > MAX_TABLE_POINTS:
            raise ModelError(f"the warp engine holds at most {MAX_TABLE_POINTS} table-profile points per batch, "
                             f"this one has {len(points)}")
        with wp.ScopedDevice(self.device):
            if self.ncol:
                self.values.assign(padded(values, np.float32))
            for view, offs, cols in self.scatters:
                wp.launch(k.scatter, (self.nworld, offs.shape[0]), inputs=[self.values, n, offs, cols], outputs=[view])
            self.profile.assign(padded(profile, np.float64))
            if len(points):
                self.points.assign(np.concatenate([points, np.zeros((MAX_TABLE_POINTS - len(points), 2))]))
            self.schedule.assign(padded(schedule, np.float64))
            self.params.assign(padded(params, np.float64))
            wp.capture_launch(self.reset_graph)  # mj_resetData's state, every world at its own qpos0
            mjw.set_const(self.m, self.d)  # mj_setConst's constants, kinematics left at qpos0
            self.fault.zero_()
            a = self.carry_args
            wp.launch(k.carry, self.nworld,
                      inputs=[self.m.body_mass, self.d.xipos, self.d.xpos, self.d.xquat, self.d.subtree_com, self.d.cdof,
                              self.m.body_rootid, self.m.body_isdofancestor, self.d.ten_J, self.m.ten_J_rowadr,
                              self.m.ten_J_rownnz, self.m.ten_J_colind, self.d.ten_length, self.m.tendon_stiffness,
                              self.d.M, a["group"], a["unbalance"], a["drum"], a["dofs"], a["elements"], a["auto"],
                              a["drum_diag"], a["gravity"], a["weight"]],
                      outputs=[self.m.tendon_lengthspring, self.inertia, self.fault])
            if any(p is not None for p in poses):
                qpos = self.d.qpos.numpy()
                for i, p in enumerate(list(poses) + [poses[-1]] * pad):
                    if p is not None:
                        qpos[i] = p
                self.d.qpos.assign(qpos)
            for x in (self.step_no, self.turns, self.bad):
                x.zero_()
            if self.reductions is not None:
                for x in (self.acc, self.first, self.sig):
                    x.zero_()

    def faults(self) -> list[str]:
        """What the carry kernel could not do, per design of the batch ('' where it did)."""
        f = self.fault.numpy()[:self.n]
        c = self.twin.contract
        out = []
        for what, which, value in f:
            if what == 1:
                out.append("the springs cannot hold the group's weight at the drawn pose (no set of spring tensions "
                           f"balances it, residual {value:.3g} N); move the anchors, or declare twin:rest_length xml")
            elif what == 2:
                out.append(f"spring {c.elements[int(which)].name} cannot carry the group's weight at this stiffness "
                           f"(its rest length would be {value:.4g} m)")
            else:
                out.append("")
        return out

    def run(self) -> None:
        """The batch's steps (after the settle, where the cabinet stands on feet); the overflow flags read."""
        wp = self.wp
        with wp.ScopedDevice(self.device):
            if self.settle_graph is not None:
                self.d.ctrl.zero_()
                for _ in range(int(round(SETTLE_S / float(self.template.opt.timestep)))):
                    wp.capture_launch(self.settle_graph)
            left = self.nstep
            while left:
                n = self.per_graph if left >= self.per_graph else 1
                wp.capture_launch(self.graphs[n])
                left -= n
            if self.reductions is not None:
                wp.launch(self.k.finish, (self.nworld, len(self.reductions)),
                          inputs=[self.red_dev["kind"], self.red_dev["sign"], self.acc], outputs=[self.out])
            wp.synchronize_device(self.device)
            flags = self.d.overflow.numpy()
        from mujoco_warp._src.types import OverflowType

        mask = 0
        for name in UNTRUSTED:
            mask |= int(getattr(OverflowType, name, 0))
        hit = flags[:self.n] & mask
        if np.any(hit):
            kinds = sorted({o.name for o in OverflowType if o.value and np.any(hit & int(o.value))})
            raise ModelError(f"the warp engine's buffers overflowed ({', '.join(kinds)}) in "
                             f"{int(np.count_nonzero(hit))} worlds: its results cannot be trusted")
        self.unstable = (flags & int(getattr(OverflowType, "BADQACC", 0))) != 0

    def measures(self) -> tuple[dict[str, np.ndarray], np.ndarray]:
        """The batch's reductions by name ((n,) each) and whether each world went bad."""
        out = self.out.numpy()[:self.n]
        got = {r.name: out[:, i] for i, r in enumerate(self.reductions)}
        bad = (self.bad.numpy()[:self.n] != 0) | self.unstable[:self.n]
        return got, bad

    def arm(self) -> np.ndarray:
        return self.first.numpy()[:self.n, L.F_ARM]

    def sensors(self, start: int, stop: int) -> tuple[np.ndarray, np.ndarray]:
        """(state, sensordata) of worlds start:stop as sim.trajectories reads them: float64,
        the drum angle with its whole turns put back, and a state that is non-finite where a world
        blew up (the time column the model's clock)."""
        sens = self.hist[start:stop].numpy().astype(np.float64)
        turns = self.turns_hist[start:stop].numpy()
        sens[:, :, int(self.angle.adr[0])] += 2 * np.pi * turns
        bad = (self.bad[start:stop].numpy() != 0) | self.unstable[start:stop]
        dt = float(self.template.opt.timestep)
        state = np.zeros((stop - start, self.nstep, 2))
        state[:, :, 0] = (np.arange(self.nstep) + 1) * dt
        state[bad, -1, 1] = np.nan
        return state, sens

    def inertias(self) -> np.ndarray:
        return self.inertia.numpy()[:self.n]

    # -- the read-back ------------------------------------------------------------------------------------------
    def compare(self, worlds: list[int], models: list[mujoco.MjModel]) -> None:
        """ModelError naming what differs where a sampled world's fields (every batched field, the
        drum's spin inertia) are not the C engine's compiled model of the same design."""
        bad = []
        for f in self.batched:
            arr = getattr(self.m, f).numpy()
            for w, x in zip(worlds, models):
                want = np.asarray(getattr(x, f), float)
                got = np.asarray(arr[w % arr.shape[0]], float).reshape(want.shape)
                if not np.allclose(got, want, rtol=READ_BACK_RTOL, atol=READ_BACK_ATOL):
                    i = int(np.argmax(np.abs(got - want)))
                    bad.append(f"world {w} {f}[{i}] {got.ravel()[i]:.7g} instead of {want.ravel()[i]:.7g}")
        for f in self.shared:  # MJWarp holds one copy for all worlds: every design must have it
            for w, x in zip(worlds, models):
                if not np.array_equal(getattr(x, f), getattr(self.template, f)):
                    bad.append(f"world {w} {f} (MJWarp shares it between worlds: run these designs apart)")
        inertia = self.inertia.numpy()
        for w, x in zip(worlds, models):
            want = float(x.dof_M0[self.drum_dof])
            if not np.isclose(inertia[w], want, rtol=READ_BACK_RTOL, atol=READ_BACK_ATOL):
                bad.append(f"world {w} drum inertia {inertia[w]:.7g} instead of {want:.7g}")
        if bad:
            raise ModelError("the designs written on the device are not the C engine's compiled models ("
                             + "; ".join(bad[:6]) + (f"; {len(bad) - 6} more" if len(bad) > 6 else "")
                             + "): this is a bug in twin, not a result")
