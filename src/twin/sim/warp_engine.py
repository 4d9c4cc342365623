"""The warp engine (SimOptions(engine="warp")): thousands of designs stepped together on MuJoCo Warp,
on a CUDA device when there is one, else on the CPU through Warp's LLVM backend.

Designs get into the device the way they get into the C engine's models: the C engine's base
(twin.sim.engine.Base, the same checks and refusals) writes each design into a compiled model and
derives its constants; the fields in which designs differ become batched fields of one MJWarp model
(a leading world axis), filled from those models field by field for the whole batch. A field that
differs but MJWarp cannot batch is refused by name, as is any feature MJWarp lacks.

One step (spin command in, mjw.step, sensors recorded, drum angle wrapped) is captured as a graph
and replayed. MJWarp computes in float32: the drum angle grows to ~1000 rad in a run, where float32
resolves only ~6e-5 rad; wrapping it into
[0, 2 pi) after each step and counting whole turns keeps every metric within 2e-4 of the C engine,
most within a few 1e-5 (tests/test_warp_engine.py). Only the sensors the metrics read are kept (detail "metrics"),
and their history comes back in slices of the designs' chunks, so memory is bounded per device
batch (worlds_for). The trajectories are then built, checked and step-checked by the C engine's
own code (sim.trajectories.trajectories, sim.checks.check_steps): the same statuses from the same tests.
"""

from __future__ import annotations

import copy
import math
import threading
import time
import weakref
from collections.abc import Callable, Iterable, Iterator, Sequence

import mujoco
import numpy as np

from twin.core import names
from twin.core.errors import InputError, ModelError
from twin.core.trajectory import Trajectory
from twin.model import design_table
from twin.model.admissible import offset_acts
from twin.model.twin_model import TwinModel
from twin.sim import engine
from twin.sim.checks import check_steps
from twin.sim.engine import base as writer
from twin.sim.options import SimOptions, options_into
from twin.sim.rollout import SETTLE_S, spin_control
from twin.sim.trajectories import trajectories

# Worlds per device batch unless SimOptions(worlds=N) says. The CPU backend runs each kernel over
# the worlds on one thread, so more worlds only grow its working set: washer2d, 12 s runs, 2 cores
# at load 12.6 (scripts/gpu_bench.py --quick): 11.9 designs/s at 32 worlds, 8.0 at 64, 5.2 at 128
# (at load 22.8 not told apart). A GPU wants tens of thousands (not measured here).
WORLDS = {"cpu": 32, "cuda": 32768}
# The sensor history of a batch may take this share of the device's free memory (CPU: this many bytes).
HISTORY_SHARE_CUDA = 0.4
HISTORY_BYTES_CPU = 1 << 30
# Steps in one captured graph: on a GPU 16 (fewer launches); on the CPU 1 (a capture there costs
# seconds, a replay's launch microseconds against a step's ~0.2 ms).
STEPS_PER_GRAPH = {"cpu": 1, "cuda": 16}
MIN_WORLDS = 8  # a small run still takes a batch of 8: fewer shapes to build
# The drum angle is wrapped after every step; scripts/gpu_bench.py --wrap-study turns this off to
# measure what the wrap buys (nothing else should).
WRAP_DRUM = True
# The state fields of an MJWarp run beyond which a world has blown up (engine.HUGE_STATE's test).
HUGE_STATE = engine.HUGE_STATE
# MJWarp overflows that make a run untrustworthy (the solver's iteration limits are not: MuJoCo's C
# engine stops there too, silently).
_UNTRUSTED = ("NEFC", "NJMAX_NNZ", "BROADPHASE", "NARROWPHASE", "CCD", "HFIELD", "CONTACT_MATCH", "NVMAX",
              "EPA_HORIZON")
# What a design can change in a model, beyond what the writer's self-check finds: every MJWarp field
# of the design table and the constants mj_setConst derives; all batched when MJWarp reads them.
_WRITTEN = design_table.WARP_FIELDS + writer.INERTIAL


def modules():
    """(warp, mujoco_warp), or the one-line error saying how to get them."""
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


def describe() -> str:
    """The device in words (for `twin simulate --engine warp`)."""
    wp, _ = modules()
    d = wp.get_device(device())
    return f"{d.alias} ({d.name})" if d.is_cuda else f"cpu ({d.name}, Warp's LLVM backend)"


def _fields():
    """MJWarp's Model array fields: name -> batchable (its spec starts with a world axis)."""
    import dataclasses as dc

    from mujoco_warp._src import types, warp_util

    return {f.name: getattr(f.type, "shape", ("",))[:1] == ("*",)
            for f in dc.fields(types.Model) if warp_util.is_array_spec(f.type)}


class Device:
    """One model under one set of run options on the device: nworld worlds stepping nstep steps,
    a graph of STEPS_PER_GRAPH steps (and one of a single step) replayed over them."""

    def __init__(self, twin: TwinModel, options: SimOptions, detail: str, nstep: int, nworld: int,
                 shared: dict[str, np.ndarray]):
        wp, mjw = modules()
        self.wp, self.mjw = wp, mjw
        # a proxy: DEVICES is keyed weakly by the model, so a device must not keep it alive
        self.twin, self.options, self.detail, self.nstep, self.nworld = weakref.proxy(twin), options, detail, nstep, nworld
        self.base = base = writer.base_for(twin, options, detail, twin.design, twin.machine)
        c = twin.contract
        m = base.model
        drum = m.joint(c.drum_joint).id
        if m.jnt_limited[drum] or m.jnt_stiffness[drum] or int(m.jnt_type[drum]) != int(mujoco.mjtJoint.mjJNT_HINGE):
            raise ModelError(f"the warp engine wraps the drum angle each step, which joint {c.drum_joint!r} forbids "
                             "(it must be a free-turning hinge: no range, no stiffness)")
        self.drum_qpos = int(m.jnt_qposadr[drum])
        self.angle = m.sensor(names.SENSOR_DRUM_ANGLE)
        if int(self.angle.type[0]) != int(mujoco.mjtSensor.mjSENS_JOINTPOS) or int(self.angle.objid[0]) != drum:
            raise ModelError(f"the warp engine needs sensor {names.SENSOR_DRUM_ANGLE!r} to be the jointpos of "
                             f"{c.drum_joint!r} (it puts the wrapped turns back into it)")
        self.spin = m.actuator(c.spin_actuator).id
        self.seconds = {"prepare": 0.0, "device": 0.0, "post": 0.0}  # where a batch's time goes (scripts/gpu_bench.py)
        self.batched, self.fixed = batched_fields(twin, options, detail)
        self.device = device()
        self.template = self._template(shared)
        with wp.ScopedDevice(self.device):
            try:
                self.m = mjw.put_model(self.template, batch_sizes={f: nworld for f in self.batched})
            except (NotImplementedError, ValueError) as e:
                raise ModelError(f"the warp engine cannot run this model exactly: {e}") from None
            self.m.opt.warn_overflow = 0  # no kernel printing (stdout carries JSON): the flags are read after
            for flag, field in (("has_tendon_stiffness", "tendon_stiffness"), ("has_tendon_damping", "tendon_damping")):
                if field in self.batched and hasattr(self.m, flag):
                    setattr(self.m, flag, True)  # put_model looks at world 0 only
            self.d = mjw.make_data(self.template, nworld=nworld)
            self.step_no = wp.zeros(1, dtype=wp.int32)
            self.table = wp.zeros((nstep, nworld), dtype=wp.float32)
            self.hist = wp.zeros((nworld, nstep, m.nsensordata), dtype=wp.float32)
            self.turns = wp.zeros(nworld, dtype=wp.int32)
            self.turns_hist = wp.zeros((nworld, nstep), dtype=wp.int32)
            self.bad = wp.zeros(nworld, dtype=wp.int32)
            from twin.sim import warp_kernels as k

            self.k = k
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

    def _capture(self, steps: int):
        wp, mjw, k = self.wp, self.mjw, self.k
        with wp.ScopedCapture(device=self.device) as cap:
            for _ in range(steps):
                wp.launch(k.set_ctrl, self.nworld, inputs=[self.step_no, self.table, self.spin], outputs=[self.d.ctrl])
                mjw.step(self.m, self.d)
                wp.launch(k.record, self.nworld,
                          inputs=[self.step_no, self.d.sensordata, self.drum_qpos, int(WRAP_DRUM), HUGE_STATE,
                                  self.d.qpos, self.d.qvel],
                          outputs=[self.hist, self.turns, self.turns_hist, self.bad])
                wp.launch(k.tick, 1, inputs=[self.step_no])
        return cap.graph

    def _capture_settle(self):
        with self.wp.ScopedCapture(device=self.device) as cap:
            self.mjw.step(self.m, self.d)  # ctrl stays zero: the drum still while the feet find the floor
        return cap.graph

    # -- a batch ------------------------------------------------------------------------------------------------
    def load(self, models: Sequence[mujoco.MjModel], poses, controls: np.ndarray) -> None:
        """The batch's designs into the worlds (padded with repeats of the last), initial states at
        rest, the spin commands (nstep, n)."""
        self.n = n = len(models)
        pad = self.nworld - n
        t = self.template
        wp = self.wp
        for f in self.batched:
            arr = getattr(self.m, f)
            length = getattr(arr.dtype, "_length_", 1)
            kind = np.int32 if getattr(arr.dtype, "_wp_scalar_type_", arr.dtype) == wp.int32 else np.float32
            shape = arr.shape + ((length,) if length > 1 else ())
            rows = np.stack([getattr(x, f) for x in models]).astype(kind)
            arr.assign(np.concatenate([rows, np.repeat(rows[-1:], pad, axis=0)]).reshape(shape))
        for x in models:
            if _opt(x) != _opt(models[0]):
                raise ModelError("the designs of one batch need the same options")
        with wp.ScopedDevice(self.device):
            wp.capture_launch(self.reset_graph)  # mj_resetData's state, as every C engine run starts from
        qpos = np.stack([t.qpos0 if p is None else p for p in poses] + [poses[-1] if poses[-1] is not None
                                                                       else t.qpos0] * (self.nworld - n))
        self.d.qpos.assign(qpos.astype(np.float32))
        table = np.empty((self.nstep, self.nworld), np.float32)
        table[:, :n] = controls.T
        table[:, n:] = controls[-1][:, None]
        self.table.assign(table)
        for a in (self.step_no, self.turns, self.bad):
            a.zero_()

    def run(self) -> None:
        """The batch's steps (after the settle, where the cabinet stands on feet)."""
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
            wp.synchronize_device(self.device)
            flags = self.d.overflow.numpy()
        from mujoco_warp._src.types import OverflowType

        mask = 0
        for name in _UNTRUSTED:
            mask |= int(getattr(OverflowType, name, 0))
        hit = flags[:self.n] & mask
        if np.any(hit):
            kinds = sorted({o.name for o in OverflowType if o.value and np.any(hit & int(o.value))})
            raise ModelError(f"the warp engine's buffers overflowed ({', '.join(kinds)}) in "
                             f"{int(np.count_nonzero(hit))} worlds: its results cannot be trusted")
        self.unstable = (flags & int(getattr(OverflowType, "BADQACC", 0))) != 0

    def sensors(self, start: int, stop: int) -> tuple[np.ndarray, np.ndarray]:
        """(state, sensordata) of worlds start:stop as sim.trajectories reads them: float64,
        the drum angle with its whole turns put back, and a state that is non-finite where a world
        blew up (the time column the model's clock)."""
        sens = self.hist[start:stop].numpy().astype(np.float64)
        turns = self.turns_hist[start:stop].numpy()
        sens[:, :, int(self.angle.adr[0])] += 2 * math.pi * turns
        bad = (self.bad[start:stop].numpy() != 0) | self.unstable[start:stop]
        dt = float(self.template.opt.timestep)
        state = np.zeros((stop - start, self.nstep, 2))
        state[:, :, 0] = (np.arange(self.nstep) + 1) * dt
        state[bad, -1, 1] = np.nan
        return state, sens


def _opt(m: mujoco.MjModel) -> tuple:
    o = m.opt
    return (float(o.timestep), int(o.integrator), tuple(o.gravity), int(o.cone), int(o.solver), int(o.iterations))


def worlds_for(twin: TwinModel, options: SimOptions, detail: str, nstep: int) -> int:
    """The most worlds per device batch: SimOptions(worlds=N), else the device's (WORLDS), no more
    than the history's memory allows (a batch of fewer designs takes the next power of two, at
    least MIN_WORLDS: few shapes to build)."""
    wp, _ = modules()
    dev = device()
    base = writer.base_for(twin, options, detail, twin.design, twin.machine)
    per = nstep * (base.model.nsensordata + 2) * 4
    if dev == "cpu":
        budget = HISTORY_BYTES_CPU
    else:
        budget = int(HISTORY_SHARE_CUDA * wp.get_device(dev).free_memory)
    want = options.worlds or WORLDS["cpu" if dev == "cpu" else "cuda"]
    return max(1, min(want, budget // per))


def _worlds(n: int, most: int) -> int:
    """Worlds for a batch of n designs: the next power of two (at least MIN_WORLDS), at most `most`."""
    return min(most, max(MIN_WORLDS, 1 << max(0, n - 1).bit_length()))


# The devices (and batched-field lists) of each model, beside the engine as the C engine's BASES are:
# keyed weakly by the model, so they go with it and never travel in a pickle.
DEVICES: weakref.WeakKeyDictionary[TwinModel, dict[tuple, object]] = weakref.WeakKeyDictionary()
_DEVICES_LOCK = threading.Lock()


def _cache(twin: TwinModel) -> dict:
    with _DEVICES_LOCK:
        return DEVICES.setdefault(twin, {})


def batched_fields(twin: TwinModel, options: SimOptions, detail: str) -> tuple[list[str], list[str]]:
    """(batched, shared): the MJWarp fields that may differ between designs and get a world axis,
    and those that may differ but MJWarp reads from one copy for all worlds (a batch whose designs
    differ in one is refused by name). Fields MJWarp does not have never reach it (numeric data,
    dof_M0: the host's post-processing reads them from each design's model)."""
    cache = _cache(twin)
    key = ("warp-fields", options.gravity, options.timestep_s, options.integrator, detail)
    if key not in cache:
        base = writer.base_for(twin, options, detail, twin.design, twin.machine)
        d, mach = writer.perturbed(twin.design, twin.machine, offset_acts(twin))
        with base.lock:
            other = base.design_model(d, mach)
            found = engine.differences(base.model, other)
            base.release([other])
        known = _fields()
        batched, shared = [], []
        for f in dict.fromkeys(found + list(_WRITTEN)):
            if f.startswith("opt.") or f not in known:
                continue  # options are checked per batch; fields MJWarp does not have do not reach it
            (batched if known[f] else shared).append(f)
        cache[key] = (batched, shared)
    return cache[key]


def _shared(models: Sequence[mujoco.MjModel], fields: Sequence[str]) -> dict[str, np.ndarray]:
    """The batch's one value of each field MJWarp shares between worlds (refused where designs differ)."""
    out = {}
    for f in fields:
        ref = getattr(models[0], f)
        if not all(np.array_equal(getattr(x, f), ref) for x in models[1:]):
            raise ModelError(f"the warp engine cannot give each design its own {f} (MJWarp shares it between "
                             "worlds): run these designs in separate calls or on the C engine")
        out[f] = ref.copy()
    return out


def _device(twin: TwinModel, options: SimOptions, detail: str, nstep: int, nworld: int,
            shared: dict[str, np.ndarray]) -> Device:
    cache = _cache(twin)
    key = ("warp", options.gravity, options.timestep_s, options.integrator, detail, nstep, nworld,
           tuple((f, v.tobytes()) for f, v in shared.items()))
    if key not in cache:
        cache[key] = Device(twin, options, detail, nstep, nworld, shared)
    return cache[key]


def refuse_unsupported(twin: TwinModel) -> None:
    """ModelError, naming it, for what the warp engine does not reproduce: controlled dampers (its
    kernels command the spin actuator alone), and a tub tilt variable (tilted designs of
    washer3d_floor came out up to 6 % off the C engine, untilted ones within 2e-6: not understood
    yet, so refused rather than approximated)."""
    if twin.contract.control is not None:
        raise ModelError(f"the warp engine does not drive controlled dampers (twin:semiactive: "
                         f"{', '.join(twin.contract.control.dampers)}); run this model with `engine='worlds'`")
    tilts = [v.name for v in twin.contract.variables if any(t.kind == "tilt" for t in v.targets)]
    if tilts:
        raise ModelError(f"the warp engine does not reproduce a tilted tub (variable {', '.join(tilts)}); "
                         "run this model with `engine='worlds'`")


def stream(twin: TwinModel, chunks: Iterable, options: SimOptions, detail: str = "full") -> Iterator[list[Trajectory]]:
    """Each chunk's trajectories, in order (chunks as twin.sim.engine.stream takes them). Chunks are
    gathered into device batches of up to worlds_for designs; each batch runs at once, then its
    chunks are built and checked one by one (their sensors copied back a chunk at a time)."""
    modules()
    refuse_unsupported(twin)
    dt = options.timestep(twin)
    pending: list = []  # (ds, ms, ps) of chunks waiting for a batch
    count = 0
    nworld = None
    for chunk in chunks:
        ds, ms, ps = (list(x) for x in chunk)
        if not ds:
            yield []
            continue
        nstep = int(round(ps[0].duration_s / dt)) + 1
        if pending and (count + len(ds) > nworld or nstep != pending[0][3]):
            yield from _batch(twin, options, detail, pending, nworld)
            pending, count = [], 0
        if not pending:
            nworld = worlds_for(twin, options, detail, nstep)
        if len(ds) > nworld:  # a chunk bigger than the device batch: in pieces, joined again
            out = []
            for s in range(0, len(ds), nworld):
                for trajs in _batch(twin, options, detail, [(ds[s:s + nworld], ms[s:s + nworld], ps[s:s + nworld], nstep)],
                                    nworld):
                    out += trajs
            yield out
            continue
        pending.append((ds, ms, ps, nstep))
        count += len(ds)
    if pending:
        yield from _batch(twin, options, detail, pending, nworld)


def _batch(twin, options, detail, pending, most) -> Iterator[list[Trajectory]]:
    nstep = pending[0][3]
    clock = time.perf_counter()
    base = writer.base_for(twin, options, detail, twin.design, twin.machine)
    ds = [d for p in pending for d in p[0]]
    ms = [m for p in pending for m in p[1]]
    ps = [q for p in pending for q in p[2]]
    with base.lock:
        models = [base.design_model(d, m) for d, m in zip(ds, ms)]
        poses = [twin.rest_pose(x, base.data) for x in models]
    dev = _device(twin, options, detail, nstep, _worlds(len(models), most),
                  _shared(models, batched_fields(twin, options, detail)[1]))
    t_mid = (np.arange(nstep) + 0.5) * float(dev.template.opt.timestep)
    dev.load(models, poses, _controls(twin, models, ps, t_mid, dev.batched))
    now = time.perf_counter()
    dev.seconds["prepare"] += now - clock
    dev.run()
    clock, now = now, time.perf_counter()
    dev.seconds["device"] += now - clock
    t = np.arange(nstep) * float(dev.template.opt.timestep)
    commands: dict = {}
    start = 0
    try:
        for cds, cms, cps, _ in pending:
            stop = start + len(cds)
            state, sens = dev.sensors(start, stop)
            mine = models[start:stop]
            trajs = trajectories(twin, cds, cms, cps, mine, poses[start:stop], state, sens, [], t, commands, detail)
            for w, tr in enumerate(trajs):
                if tr.status == "diverged" and dev.unstable[start + w]:
                    tr.message = "MuJoCo Warp found the simulation unstable (NaN, Inf or huge value in qacc)"
            check_steps(twin, trajs, mine, cps, options, simulate)
            dev.seconds["post"] += time.perf_counter() - now
            yield trajs
            now = time.perf_counter()
            start = stop
    finally:
        with base.lock:
            base.release(models)


def _controls(twin: TwinModel, models, profiles, t_mid: np.ndarray, batched: Sequence[str]) -> np.ndarray:
    """(n, nstep) spin commands: simulation.spin_control's for every design, computed per profile
    and drum inertia at once where the servo's gain and gear are the same in every design (the
    first design checked against spin_control itself), else design by design."""
    c = twin.contract
    spin = models[0].actuator(c.spin_actuator).id
    if any(not np.array_equal(getattr(x, f)[spin], getattr(models[0], f)[spin]) for x in models[1:]
           for f in ("actuator_gainprm", "actuator_biasprm", "actuator_gear")):
        return np.array([spin_control(x, p, t_mid, c.spin_actuator, c.drum_joint) for x, p in zip(models, profiles)])
    first = spin_control(models[0], profiles[0], t_mid, c.spin_actuator, c.drum_joint)
    a = models[0].actuator(c.spin_actuator)
    kv, gear = float(a.gainprm[0]), float(a.gear[0])
    dof = models[0].jnt_dofadr[models[0].joint(c.drum_joint).id]
    inertia = np.array([x.dof_M0[dof] for x in models])
    out = np.empty((len(models), len(t_mid)))
    by_profile: dict = {}
    for i, p in enumerate(profiles):
        by_profile.setdefault(p, []).append(i)
    for p, rows in by_profile.items():
        out[rows] = gear * p.omega(t_mid) + inertia[rows, None] * p.domega(t_mid) / (gear * kv)
    if not np.array_equal(out[0], first):
        raise ModelError("the warp engine's spin commands differ from simulation.spin_control's")
    return out


def simulate(twin: TwinModel, designs, machines, profiles, options: SimOptions,
             progress: Callable[[int], None] | None = None) -> list[Trajectory]:
    """simulation.simulate on the warp engine (inputs already broadcast): every trajectory, complete."""
    out: list[Trajectory] = []
    for trajs in stream(twin, engine.chunks_of(designs, machines, profiles, options.chunk), options, "full"):
        out += trajs
        if progress:
            progress(len(trajs))
    return out
