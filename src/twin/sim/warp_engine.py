"""The warp engine (SimOptions(engine="warp")): thousands of designs stepped together on MuJoCo Warp,
on a CUDA device when there is one, else on the CPU through Warp's LLVM backend.

The host's part of a batch is a few array operations: the designs become a designs x variables
array, the writer turns it into the values the design table places (twin.model.writer.edit_arrays,
the same rules and refusals as one design's edits), and the profiles and machines become a row of
parameters per world. Everything else happens on the device (twin.sim.warp_device): the values
scattered into the batched fields, the constants derived, the springs' weight carried at each
world's own qpos0, the spin command and the controlled dampers' schedule computed each step from
the profile and the step counter, and the measures accumulated as the run goes
(twin.sim.warp_measures): a few dozen floats per world come back, so a world's device memory does
not grow with the run's length. The C engine checks the device: the first, the last and one drawn
design of every batch are compiled by its writer and their fields read back against the device's.

evaluate_stream (metrics) keeps the device stepping one batch while the host prepares the next and
builds the last one's Metrics, and streams a sweep of any size through device-sized batches.
stream (full trajectories, for recordings) records every step's sensors of a bounded batch and
hands them to the C engine's own trajectory code.

MJWarp computes in float32: the drum angle grows to ~1000 rad in a run, where float32 resolves only
~6e-5 rad; wrapping it into [0, 2 pi) after each step and counting whole turns keeps every metric
within 2e-4 of the C engine (tests/test_warp_engine.py). A field that differs between designs but
MJWarp cannot batch is refused by name, as is any feature MJWarp lacks.
"""

from __future__ import annotations

import collections
import concurrent.futures
import copy
import dataclasses
import threading
import time
import weakref
from collections.abc import Callable, Iterable, Iterator

import numpy as np

from twin.core import names
from twin.core.errors import InputError, ModelError
from twin.core.machine import MODEL_SERVO, NO_INTEGRAL
from twin.core.metrics import SPIN_UP_FRACTION, Metrics, Windows
from twin.core.profiles import RPM
from twin.core.trajectory import Trajectory
from twin.model import design_table, writer as model_writer
from twin.model.admissible import offset_acts
from twin.model.twin_model import TwinModel
from twin.sim import engine
from twin.sim import warp_layout as L
from twin.sim import warp_measures as measures
from twin.sim.checks import ENVELOPE, STEP_TOLERANCE, check_friction_settings, check_steps, in_envelope
from twin.sim.engine import base as writer
from twin.sim.options import SimOptions
from twin.sim.trajectories import trajectories
from twin.sim.warp_device import Device, device, mjwarp_fields, modules, refuse_limits

# Worlds per device batch unless SimOptions(worlds=N) says. The CPU backend runs each kernel over
# the worlds on one thread, so more worlds only grow its working set; a GPU wants tens of thousands.
WORLDS = {"cpu": 32, "cuda": 32768}
# The sensor history of a full-trajectory batch may take this share of the device's free memory
# (CPU: this many bytes); a metrics batch keeps no history.
HISTORY_SHARE_CUDA = 0.4
HISTORY_BYTES_CPU = 1 << 30
MIN_WORLDS = 8  # a small run still takes a batch of 8: fewer shapes to build
# What a design can change in a model, beyond what the writer's self-check finds: every MJWarp field
# of the design table and the constants mj_setConst derives; all batched when MJWarp reads them.
_WRITTEN = design_table.WARP_FIELDS + writer.INERTIAL
_SAMPLE = np.random.default_rng(0)  # the drawn world of each batch's read-back


def describe() -> str:
    """The device in words (for `twin simulate --engine warp`)."""
    wp, _ = modules()
    d = wp.get_device(device())
    return f"{d.alias} ({d.name})" if d.is_cuda else f"cpu ({d.name}, Warp's LLVM backend)"


def refuse_unsupported(twin: TwinModel) -> None:
    """ModelError, naming it, before any work, for what the warp engine does not reproduce: a feedback
    law for controlled dampers (its command comes from the run's sensors, stepped from Python on the
    C engine; the schedule law runs on the device), and what its kernels do not hold (refuse_limits)."""
    control = twin.contract.control
    if control is not None and control.feedback:
        raise ModelError(f"the warp engine does not run the {control.law!r} feedback law of controlled dampers "
                         f"(twin:semiactive: {', '.join(control.dampers)}; its command needs the run's sensors); "
                         "run this model with `engine='worlds'`")
    if twin.drawn.loop.integral:
        raise ModelError(f"{twin.where} draws a PI speed loop's integral actuator ({names.SPIN_INTEGRAL!r}); the warp "
                         "engine runs the model's velocity servo alone (it wraps the drum's angle each step, which "
                         "the integral term reads): run it with `engine='worlds'`")
    refuse_limits(twin, writer.base_for(twin, SimOptions(), "metrics", twin.design, twin.machine).model)


def refuse_speed_loop(machines) -> None:
    """ModelError, naming it, for a machine whose drive's speed loop is not the model's own velocity
    servo (speed_kp_Nms, speed_ki_Nm: the warp kernels command the servo with the model's kv, and wrap
    the drum's angle each step, which a PI drive's integral term reads)."""
    for m in machines:
        if m.speed_kp_Nms != MODEL_SERVO or m.speed_ki_Nm != NO_INTEGRAL:
            raise ModelError(f"the warp engine runs the model's own velocity servo, not a machine's speed loop "
                             f"(speed_kp_Nms {m.speed_kp_Nms:g}, speed_ki_Nm {m.speed_ki_Nm:g}): run it with "
                             "`engine='worlds'`")


# -- sizes -----------------------------------------------------------------------------------------------------
def worlds_for(twin: TwinModel, options: SimOptions, detail: str, nstep: int) -> int:
    """The most worlds per device batch: SimOptions(worlds=N), else the device's (WORLDS); a
    full-trajectory batch no more than its history's memory allows."""
    wp, _ = modules()
    dev = device()
    want = options.worlds or WORLDS["cpu" if dev == "cpu" else "cuda"]
    if detail != "full":
        return want
    base = writer.base_for(twin, options, detail, twin.design, twin.machine)
    per = nstep * (base.model.nsensordata + 2) * 4
    budget = HISTORY_BYTES_CPU if dev == "cpu" else int(HISTORY_SHARE_CUDA * wp.get_device(dev).free_memory)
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
    dof_M0: the host reads them from the design, the drum's inertia from the device's mass matrix)."""
    cache = _cache(twin)
    key = ("warp-fields", options.gravity, options.timestep_s, options.integrator, detail)
    if key not in cache:
        base = writer.base_for(twin, options, detail, twin.design, twin.machine)
        d, mach = writer.perturbed(twin.design, twin.machine, offset_acts(twin))
        with base.lock:
            other = base.design_model(d, mach)
            found = engine.differences(base.model, other)
            base.release([other])
        known = mjwarp_fields()
        batched, shared = [], []
        for f in dict.fromkeys(found + list(_WRITTEN)):
            if f.startswith("opt.") or f not in known:
                continue  # options are checked per batch; fields MJWarp does not have do not reach it
            (batched if known[f] else shared).append(f)
        cache[key] = (batched, shared)
    return cache[key]


# -- a batch on the host -----------------------------------------------------------------------------------------
@dataclasses.dataclass
class Batch:
    """A batch of runs as the device takes it, and what the host keeps to read its results."""

    ds: list
    ms: list
    ps: list
    nstep: int
    values: np.ndarray  # designs x columns (the design table's keys, flattened)
    raw: dict  # the design table's key -> values ((n,) or (n, k))
    profile: np.ndarray
    points: np.ndarray
    schedule: np.ndarray
    params: np.ndarray
    shared: dict
    poses: list
    sample: dict  # world -> the C engine's compiled model of its design
    profiles: list  # the distinct profiles, and each run's among them
    pi: np.ndarray


def _unique(items) -> tuple[list, np.ndarray]:
    """The distinct items (equal ones once) and each item's index among them: by identity first
    (a sweep repeats one machine and one profile object), then by value."""
    first: dict[int, int] = {}
    which = np.fromiter((first.setdefault(id(x), i) for i, x in enumerate(items)), dtype=np.int64, count=len(items))
    by_value: dict = {}
    rep = {i: by_value.setdefault(items[i], len(by_value)) for i in sorted(set(first.values()))}
    return list(by_value), np.array([rep[i] for i in which.tolist()], np.int64) if len(rep) > 1 else np.zeros(len(items), np.int64)


def _profile_rows(profiles, which: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """(one row of parameters per run, the table points of the table profiles)."""
    rows, points = [], []
    for p in profiles:
        r = np.zeros(L.NPROFILE)
        r[L.P_KIND] = {"ramp": L.KIND_RAMP, "updown": L.KIND_UPDOWN, "table": L.KIND_TABLE}[p.kind]
        r[L.P_N], r[L.P_TAU] = p.rpm * RPM, p.tau_s
        if p.kind == "table":
            r[L.P_TABLE_AT], r[L.P_TABLE_N] = len(points), len(p.times_s)
            points += list(zip(p.times_s, p.rpms))
        if p.has_plateau:
            r[L.P_PLATEAU], r[L.P_PLATEAU_W], r[L.P_PLATEAU_S] = 1.0, p.plateau_rpm * RPM, p.plateau_s
            r[L.P_W_END] = p.plateau_rpm * RPM * -np.expm1(-p.plateau_s / p.tau_s)
        if p.kind == "updown":
            r[L.P_DOWN_AT], r[L.P_TAU_DOWN] = p.down_at_s, p.tau_down_s
            r[L.P_W_DOWN] = float(p.omega(np.array(p.down_at_s)))
        rows.append(r)
    return np.array(rows)[which], np.array(points, float).reshape(-1, 2)


def _machine_arrays(machines, which: np.ndarray) -> dict[str, np.ndarray]:
    from twin.core.machine import FIELDS

    return {f: np.array([getattr(m, f) for m in machines], float)[which] for f in FIELDS}


def prepare(twin: TwinModel, options: SimOptions, detail: str, ds, ms, ps, nstep: int, sample: bool = True) -> Batch:
    """A batch's host part: designs, machines and profiles as arrays, the values the design table
    places (InputError for a design the writer refuses), and the C engine's models of the sampled
    designs (every design's where the rest pose is solved on the host: twin:rest_length xml)."""
    c = twin.contract
    want = twin.variable_names
    for d in ds:
        if d.names != want:
            twin.check_design(d)  # its InputError
    X = np.array([d.as_tuple() for d in ds], float).reshape(len(ds), len(want))
    machines, mi = _unique(ms)
    refuse_speed_loop(machines)
    M = _machine_arrays(machines, mi)
    raw = model_writer.edit_arrays(twin.drawn, X, M)
    n = len(ds)
    batched, fixed = batched_fields(twin, options, detail)
    base = writer.base_for(twin, options, detail, twin.design, twin.machine)
    table = _table(twin, options, detail)
    shared = {}
    for f in fixed:  # a field MJWarp shares: the batch's designs must agree in it
        keys = [k for k in raw if any(p.field == f for p, _ in table.places(k))]
        if not keys:
            continue
        if any(not np.all(raw[k] == raw[k][:1]) for k in keys):
            raise ModelError(f"the warp engine cannot give each design its own {f} (MJWarp shares it between "
                             "worlds): run these designs in separate calls or on the C engine")
        shared[f] = table.arrays({k: raw[k][:1] for k in keys}, 1)[f][0]
    values = np.concatenate([raw[k].reshape(n, -1).astype(np.float32) for k in raw], axis=1)
    profiles, pi = _unique(ps)
    profile, points = _profile_rows(profiles, pi)
    schedule = np.zeros((n, 2))
    if c.control is not None:
        law = model_writer.control_arrays(c, X)
        schedule[:, 0], schedule[:, 1] = law["on_rpm"], law["off_rpm"]
    params = np.zeros((n, L.NPARAMS))
    params[:, L.P_MACHINE_MASS], params[:, L.P_FRICTION] = M["machine_mass_kg"], M["friction"]
    params[:, L.P_CABINET_MASS] = M["machine_mass_kg"] - M["group_mass_kg"]
    params[:, L.P_SPIN_UP_LEVEL] = SPIN_UP_FRACTION * np.array([p.top_rpm * RPM for p in profiles])[pi]
    poses: list = [None] * n
    worlds = sorted({0, n - 1, int(_SAMPLE.integers(n))}) if sample else []
    if c.rest_length != "equilibrium":
        worlds = list(range(n))
    models = {}
    with base.lock:
        for w in worlds:
            models[w] = base.design_model(ds[w], ms[w])
            if c.rest_length != "equilibrium":
                poses[w] = twin.rest_pose(models[w], base.data)
    return Batch(list(ds), list(ms), list(ps), nstep, values, raw, profile, points, schedule, params, shared, poses,
                 models, profiles, pi)


def _table(twin: TwinModel, options: SimOptions, detail: str) -> design_table.DesignTable:
    cache = _cache(twin)
    key = ("table", options.gravity, options.timestep_s, options.integrator, detail)
    if key not in cache:
        cache[key] = design_table.DesignTable(writer.base_for(twin, options, detail, twin.design, twin.machine).model)
    return cache[key]


def _device(twin: TwinModel, options: SimOptions, detail: str, b: Batch, nworld: int, windows, stride: int) -> Device:
    cache = _cache(twin)
    keys = tuple((k, v.shape[1:]) for k, v in b.raw.items())
    key = ("warp", options.gravity, options.timestep_s, options.integrator, detail, b.nstep, nworld, windows, stride,
           keys, tuple((f, v.tobytes()) for f, v in b.shared.items()))
    if key not in cache:
        base = writer.base_for(twin, options, detail, twin.design, twin.machine)
        slots = measures.slots(twin, base.model)
        dt = float(base.model.opt.timestep)
        reductions = (measures.plan(slots, windows, b.nstep, dt, stride) if detail == "metrics" else None)
        cache[key] = Device(twin, options, detail, b.nstep, nworld, b.shared, batched_fields(twin, options, detail)[0],
                            keys, reductions, slots)
    return cache[key]


def _load(dev: Device, b: Batch) -> None:
    """The batch into the device, its sampled worlds read back against the C engine's models."""
    dev.load(b.values, b.profile, b.points, b.schedule, b.params, b.poses)
    faults = dev.faults()
    for i, why in enumerate(faults):
        if why:
            raise (InputError if "rest length" in why else ModelError)(why)
    dev.compare(sorted(b.sample), [b.sample[w] for w in sorted(b.sample)])


# -- measures: Metrics of a batch ----------------------------------------------------------------------------------
_TOPS: dict = {}


def _top(p, nstep: int, dt: float) -> tuple[float, float]:
    """(the profile's top commanded speed over the samples, over 4001 points of the run: the step numbers')."""
    key = (p, nstep, dt)
    if key not in _TOPS:
        _TOPS[key] = (float(np.max(np.abs(p.omega(np.arange(nstep) * dt)))),
                      float(np.max(np.abs(p.omega(np.linspace(0.0, p.duration_s, 4001))))))
    return _TOPS[key]


def _envelope(twin: TwinModel, dev: Device, b: Batch, inertia: np.ndarray) -> np.ndarray:
    """Whether each run's step lies inside the validated envelope (twin.sim.checks.in_envelope,
    for the batch at once)."""
    t = dev.base.model  # the designs' own values where they write none (the template switches friction on)
    n = len(b.ds)
    name = model_writer.integrator_name(t.opt.integrator)
    dt = float(t.opt.timestep)
    fields = dev.table.arrays({k: v for k, v in b.raw.items()}, n)

    def field(f):
        return fields[f] if f in fields else np.repeat(getattr(t, f)[None], n, axis=0)

    on = np.concatenate([field("tendon_frictionloss") > 0, field("dof_frictionloss") > 0], axis=1)
    fric = on.any(axis=1)
    inside = np.zeros(n, bool)
    for pattern in {tuple(row) for row in on[fric]}:  # the friction study's envelope: a model's, by its parts
        m = copy.copy(t)
        m.tendon_frictionloss[:] = np.array(pattern[:t.ntendon], float)
        m.dof_frictionloss[:] = np.array(pattern[t.ntendon:], float)
        inside[(on == np.array(pattern)).all(axis=1)] = in_envelope(m, b.ps[0], twin)[0]
    env = ENVELOPE.get(name)
    plain = ~fric
    if env is None or not plain.any():
        return inside
    c = twin.contract
    group = [t.body(x).id for x in c.group_bodies]
    mass = field("body_mass")[:, group].sum(axis=1)
    k = field("tendon_stiffness").sum(axis=1) + field("jnt_stiffness").sum(axis=1)
    c_max = field("tendon_damping").astype(float).copy()
    tau = np.full(n, np.inf)
    if c.control is not None:
        gain, dyn = field("actuator_gainprm"), field("actuator_dynprm")
        for d in c.control.dampers:
            i = t.actuator(c.control.actuator(d)).id
            c_max[:, t.tendon(d).id] += np.maximum(0.0, -gain[:, i, 2])
            tau = np.minimum(tau, dyn[:, i, 0])
    top = np.array([_top(p, b.nstep, dt)[1] for p in b.profiles])[b.pi]
    numbers = {"spin": top * dt, "servo": measures.servo_number(dev.kv, dev.gear, dt, inertia),
               "suspension": np.sqrt(np.maximum(k, 0.0) / mass) * dt, "control": dt / tau,
               "damping": c_max.sum(axis=1) * dt / mass}
    over = np.zeros(n, bool)
    for key, limit in env.items():
        over |= numbers[key] > limit * (1 + 1e-9)
    inside[plain] = ~over[plain]
    return inside


def _statuses(dev: Device, b: Batch, got, bad, inertia) -> np.ndarray:
    dt = float(dev.template.opt.timestep)
    top = np.array([_top(p, b.nstep, dt)[0] for p in b.profiles])[b.pi]
    limit = measures.servo_limit(model_writer.integrator_name(dev.template.opt.integrator))
    servo = measures.servo_number(dev.kv, dev.gear, dt, inertia)
    coarse = servo > limit * (1 + 1e-9) if limit is not None else np.zeros(len(servo), bool)
    return measures.statuses(got, bad, top, coarse)


def _measure(twin: TwinModel, options: SimOptions, b: Batch, windows, stride: int = 1):
    """Load and run a batch on the device (metrics detail); (device, reductions by name, bad, inertia, arm)."""
    nworld = _worlds(len(b.ds), worlds_for(twin, options, "metrics", b.nstep))
    dev = _device(twin, options, "metrics", b, nworld, windows, stride)
    clock = time.perf_counter()
    _load(dev, b)
    with dev.base.lock:  # the sampled models are read back: written over by later designs
        dev.base.release(list(b.sample.values()))
    dev.run()
    got, bad = dev.measures()
    out = (dev, dict(got), bad, dev.inertias(), dev.arm())
    dev_seconds = time.perf_counter() - clock
    SECONDS["device"] += dev_seconds
    return out


SECONDS = {"prepare": 0.0, "device": 0.0, "post": 0.0}  # where the warp engine's time goes (scripts/gpu_bench.py)


def _step_check(twin: TwinModel, options: SimOptions, dev: Device, b: Batch, got, status: np.ndarray,
                inertia: np.ndarray, on_device) -> np.ndarray:
    """twin.sim.checks.check_steps on the device: the ok runs outside the validated envelope (all,
    with check_step always) repeated at half the step; a repeat that disagrees makes the run
    step_not_converged."""
    if options.check_step == "never":
        return status
    ok = status == "ok"
    todo = ok & (np.ones(len(ok), bool) if options.check_step == "always" else ~_envelope(twin, dev, b, inertia))
    idx = np.flatnonzero(todo)
    if not idx.size:
        return status
    dt = float(dev.template.opt.timestep)
    half = dataclasses.replace(options, timestep_s=dt / 2, check_step="never")
    nstep2 = int(round(b.ps[0].duration_s / (dt / 2))) + 1
    a = measures.check_values(got)[idx]
    for s in range(0, len(idx), worlds_for(twin, half, "metrics", nstep2)):
        part = idx[s:s + worlds_for(twin, half, "metrics", nstep2)]
        hb = prepare(twin, half, "metrics", [b.ds[i] for i in part], [b.ms[i] for i in part],
                     [b.ps[i] for i in part], nstep2)
        hdev, hgot, hbad, hinertia, _ = on_device(twin, half, hb, None, 2)
        fine = _statuses(hdev, hb, hgot, hbad, hinertia)
        diff = measures.check_difference(a[s:s + len(part)], measures.check_values(hgot))
        for j, i in enumerate(part):
            if fine[j] != "ok" or diff[j] > STEP_TOLERANCE:
                status[i] = "step_not_converged"
    return status


def _metrics(twin: TwinModel, options: SimOptions, b: Batch, windows: Windows, measured, on_device) -> list[Metrics]:
    """The batch's Metrics from its measures (its runs outside the step envelope repeated at half the step)."""
    dev, got, bad, inertia, arm = measured
    clock = time.perf_counter()
    status = _statuses(dev, b, got, bad, inertia)
    held = time.perf_counter()
    status = _step_check(twin, options, dev, b, got, status, inertia, on_device)
    clock += time.perf_counter() - held  # the repeats' time is the device's (and their preparing)
    dt = float(dev.template.opt.timestep)
    (_, _), (st0, st1) = measures.windows_steps(windows, b.nstep, dt)
    got["spin_st_count"] = np.full(len(b.ds), float(st1 - st0 + 1))
    got["nstep"] = b.nstep
    out = measures.metrics(got, status, dev.slots, b.profiles, b.pi, dt, arm, windows)
    SECONDS["post"] += time.perf_counter() - clock
    return out


def _pieces(twin: TwinModel, chunks: Iterable, options: SimOptions, detail: str) -> Iterator[tuple[list, list]]:
    """Device batches of runs from the chunks: (the runs (d, m, p, nstep), the sizes of the chunks
    that end in this batch, in order). Consecutive runs of one length share a batch of up to
    worlds_for runs; a chunk bigger than that goes through in pieces."""
    dt = options.timestep(twin)
    runs: list = []
    ends: list = []
    nstep = None
    for chunk in chunks:
        ds, ms, ps = (list(x) for x in chunk)
        steps = int(round(ps[0].duration_s / dt)) + 1 if ds else nstep
        if runs and steps != nstep:
            yield runs, ends
            runs, ends = [], []
        nstep = steps
        most = worlds_for(twin, options, detail, steps) if ds else 0
        for i in range(len(ds)):
            runs.append((ds[i], ms[i], ps[i], steps))
            if len(runs) == most and i < len(ds) - 1:
                yield runs, ends
                runs, ends = [], []
        ends.append(len(ds))
        if ds and len(runs) >= most:
            yield runs, ends
            runs, ends = [], []
    if runs or ends:
        yield runs, ends


def evaluate_stream(twin: TwinModel, chunks: Iterable, options: SimOptions, windows: Windows) -> Iterator[list[Metrics]]:
    """Each chunk's Metrics, in order (chunks as twin.sim.engine.stream takes them; windows checked
    against them). While the device steps one batch, the host prepares the next and builds the
    Metrics of the one before."""
    modules()
    refuse_unsupported(twin)
    base = writer.base_for(twin, options, "metrics", twin.design, twin.machine)
    check_friction_settings(twin, base.model, options)
    done: list[Metrics] = []
    with concurrent.futures.ThreadPoolExecutor(1, thread_name_prefix="twin-warp") as pool:
        def on_device(*args):  # every device call in turn, on the pool's one thread
            return pool.submit(_measure, *args).result()

        def post(job) -> Iterator[list[Metrics]]:
            future, b, ends = job
            if b is not None:
                done.extend(_metrics(twin, options, b, windows, future.result(), on_device))
            for size in ends:
                yield done[:size]
                del done[:size]

        queue: collections.deque = collections.deque()
        for runs, ends in _pieces(twin, chunks, options, "metrics"):
            b = None
            if runs:
                clock = time.perf_counter()
                b = prepare(twin, options, "metrics", [r[0] for r in runs], [r[1] for r in runs],
                            [r[2] for r in runs], runs[0][3])
                SECONDS["prepare"] += time.perf_counter() - clock
            queue.append((pool.submit(_measure, twin, options, b, windows) if b is not None else None, b, ends))
            while len(queue) > 1:  # the device steps the newest batch while the host reads the one before
                yield from post(queue.popleft())
        while queue:
            yield from post(queue.popleft())


# -- full trajectories -------------------------------------------------------------------------------------------
def stream(twin: TwinModel, chunks: Iterable, options: SimOptions, detail: str = "full") -> Iterator[list[Trajectory]]:
    """Each chunk's trajectories, in order (chunks as twin.sim.engine.stream takes them): every
    step's sensors recorded on the device, in batches bounded by their history's memory, then
    built, checked and step-checked by the C engine's own code (sim.trajectories, sim.checks)."""
    modules()
    refuse_unsupported(twin)
    base = writer.base_for(twin, options, detail, twin.design, twin.machine)
    check_friction_settings(twin, base.model, options)
    done: list[Trajectory] = []
    for runs, ends in _pieces(twin, chunks, options, detail):
        if runs:
            done.extend(_trajectories(twin, options, detail, runs))
        for size in ends:
            yield done[:size]
            del done[:size]


def _trajectories(twin: TwinModel, options: SimOptions, detail: str, runs) -> list[Trajectory]:
    nstep = runs[0][3]
    ds, ms, ps = [r[0] for r in runs], [r[1] for r in runs], [r[2] for r in runs]
    b = prepare(twin, options, detail, ds, ms, ps, nstep)
    base = writer.base_for(twin, options, detail, twin.design, twin.machine)
    with base.lock:  # the trajectories read each design's compiled model
        models = [b.sample[i] if i in b.sample else base.design_model(d, m) for i, (d, m) in enumerate(zip(ds, ms))]
    try:
        dev = _device(twin, options, detail, b, _worlds(len(ds), worlds_for(twin, options, detail, nstep)), None, 1)
        _load(dev, b)
        dev.run()
        dt = float(dev.template.opt.timestep)
        t = np.arange(nstep) * dt
        state, sens = dev.sensors(0, len(ds))
        trajs = trajectories(twin, ds, ms, ps, models, b.poses, state, sens, [], t, {}, detail)
        for w, tr in enumerate(trajs):
            if tr.status == "diverged" and dev.unstable[w]:
                tr.message = "MuJoCo Warp found the simulation unstable (NaN, Inf or huge value in qacc)"
        check_steps(twin, trajs, models, ps, options, simulate)
        return trajs
    finally:
        with base.lock:
            base.release(models)


def simulate(twin: TwinModel, designs, machines, profiles, options: SimOptions,
             progress: Callable[[int], None] | None = None, detail: str = "full") -> list[Trajectory]:
    """simulation.simulate on the warp engine (inputs already broadcast): every trajectory, complete
    (detail "drive" too: the device records every series either way)."""
    out: list[Trajectory] = []
    for trajs in stream(twin, engine.chunks_of(designs, machines, profiles, options.chunk), options, "full"):
        out += trajs
        if progress:
            progress(len(trajs))
    return out


def memory_per_world(twin: TwinModel, options: SimOptions, duration_s: float, detail: str = "metrics",
                     nworld: int = MIN_WORLDS) -> int:
    """Bytes of device memory a world takes (its state, its batched fields, the accumulators or the
    history) for runs of duration_s, measured on a device of nworld worlds: every array the
    device holds for its worlds, divided by their number."""
    from twin.core.profiles import SpinProfile

    profile = SpinProfile(duration_s=duration_s)
    dt = options.timestep(twin)
    nstep = int(round(duration_s / dt)) + 1
    b = prepare(twin, options, detail, [twin.design], [twin.machine], [profile], nstep, sample=False)
    windows = Windows.for_profile(profile) if detail == "metrics" else None
    dev = _device(twin, options, detail, b, nworld, windows, 1)
    wp, _ = modules()
    seen: set[int] = set()

    def size(obj, every: bool) -> int:
        out = 0
        for v in vars(obj).values():
            for x in (v.values() if isinstance(v, dict) else (v,)):
                if isinstance(x, wp.array):
                    if x.ptr not in seen and (every or (x.ndim and x.shape[0] == nworld)):
                        seen.add(x.ptr)
                        out += x.size * wp.types.type_size_in_bytes(x.dtype)
                elif dataclasses.is_dataclass(x) and not isinstance(x, type) and x is not dev.m:
                    out += size(x, every)  # MJWarp's nested structs (contacts, constraint rows)
        return out

    # the device's own arrays and MJWarp's data, whole; the model's fields that have a world axis
    return (size(dev.d, True) + size(dev.m, False) + size(dev, True)) // nworld
