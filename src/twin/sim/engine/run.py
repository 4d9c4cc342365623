"""The local engine behind simulate and evaluate: designs written into compiled models, many washers
in one MjModel, and each chunk's rollout running while the chunk before it is post-processed.

Why: one mj_step of a 3-DOF washer is mostly fixed cost, and compiling an MJCF per design takes
about 2 ms. Per model and run options a base is compiled once through the spec path
(TwinModel.build: the same checks and refusals), then each design's values (TwinModel.edits) are
written into a copy of it (mj_setConst after), and copied from there into one world's slots of a
model holding several washers (attached under name prefixes; they share nothing). The results are
those of one compiled model per design (SimOptions(engine="models")): bit for bit where no constraint
solver runs over several worlds, and within the solver's tolerance (2e-8 relative; it scales with the
mean inertia the batched worlds share) where one does (tests/test_engine.py, tests/test_determinism.py).

A model of many worlds runs with MuJoCo's auto-reset off: when one world blows up the model stops
(its time stalls) instead of resetting every world. Its culprit (the DOF MuJoCo names, or the
world that left its bounds) is run alone on the one-model-per-design path, for the old status and
message, and the other designs of that model run again without it, so one bad design never spoils
a batch.

Fallbacks (plan() names them): contact models run one world per model, measured fastest
(WORLDS; SimOptions(worlds=N) still batches them, each world's contacts on a bit of its own); a
model whose contacts use more than one contype/conaffinity mask, or whose state holds more than
time, qpos, qvel and act, runs one world per model; a model the compiled-model writer cannot
reproduce (checked against the spec path once per base) compiles every design from its spec.
"""

from __future__ import annotations

import collections
import concurrent.futures
import dataclasses
import functools
import itertools
import threading
from collections.abc import Callable, Iterable, Iterator, Sequence

import mujoco
import numpy as np

from twin.core.design import Design
from twin.core.machine import Machine
from twin.core.profiles import SpinProfile
from twin.model.twin_model import TwinModel
from twin.core.trajectory import Trajectory
from twin.sim import control as control_mod
from twin.sim.checks import check_friction_settings, check_steps
from twin.sim.engine.base import base_for
from twin.sim.engine.trim import FULL, HUGE_STATE, IN_FLIGHT, ROLLOUTS
from twin.sim.engine.worlds import Worlds
from twin.sim.options import SimOptions
from twin.sim.rollout import drive_controls, rollout, rollout_designs
from twin.sim.trajectories import trajectories


@dataclasses.dataclass(frozen=True)
class Plan:
    """How the engine runs a model: washers per MjModel, how designs get into models, and why not more."""

    worlds: int
    writer: str  # "compiled": written into a compiled base; "spec": compiled from the MJCF per design
    kind: str  # plain | constraints | contacts
    notes: tuple[str, ...] = ()


def plan(twin: TwinModel, options: SimOptions | None = None, detail: str = "metrics") -> Plan:
    """What the engine does with this model and these options (it builds the base to find out)."""
    options = options or SimOptions()
    base = base_for(twin, options, detail, twin.design, twin.machine)
    return Plan(base.worlds_max(options), "compiled" if base.fast else "spec", base.kind,
                tuple(base.notes + base.why_one(options)))


# -- running a chunk -------------------------------------------------------------------------------------
@dataclasses.dataclass
class _Batch:
    """Designs of a chunk that ran in one model: their places in the chunk, their design models, and
    the many-world model's maps (None: each design in a model of its own)."""

    index: list[int]
    models: list[mujoco.MjModel]
    worlds: Worlds | None = None


class _Run:
    """One simulate/evaluate call: its base, time base and options; prepares, rolls and finishes chunks."""

    def __init__(self, twin: TwinModel, options: SimOptions, detail: str, nstep: int, dt: float,
                 design: Design, machine: Machine):
        self.twin, self.options, self.detail = twin, options, detail
        self.base = base_for(twin, options, "metrics" if detail == "metrics" else "full", design, machine)
        check_friction_settings(twin, self.base.model, options)
        self.nstep, self.dt = nstep, dt
        self.t = np.arange(nstep) * dt
        self.t_mid = (np.arange(nstep) + 0.5) * dt
        self.commands: dict[SpinProfile, np.ndarray] = {}
        self.settle = twin.contract.cabinet_free
        self.wmax = self.base.worlds_max(options)
        self._buffers: dict[tuple, list[np.ndarray]] = {}  # rollout outputs done with, by shape
        self._lock = threading.Lock()

    def buffer(self, shape: tuple) -> np.ndarray:
        """An array to roll out into: one given back (a fresh one costs its page faults), else new."""
        with self._lock:
            free = self._buffers.get(shape)
            return free.pop() if free else np.empty(shape)

    def give_back(self, arrays) -> None:
        """Arrays done with (a chunk's rollout outputs, or its trajectories' series): free for the next."""
        with self._lock:
            for array in arrays:
                self._buffers.setdefault(array.shape, []).append(array)

    def release(self, models) -> None:
        with self.base.lock:
            self.base.release(models)

    def prepare(self, ds, ms):
        """Design models and rest poses of a chunk (the spec path's InputError/ModelError, in order)."""
        with self.base.lock:
            models = [self.base.design_model(d, m) for d, m in zip(ds, ms)]
            poses = [self.twin.rest_pose(m, self.base.data) for m in models]
        return models, poses

    def roll(self, ps, models, poses, index=None):
        """Roll designs of a chunk (index: which; None: all), as many washers per model as pays;
        (batches, state, sensordata, warnings) of the one rollout call."""
        return self.stage(ps, models, poses, index)()

    def stage(self, ps, models, poses, index=None) -> Callable[[], tuple]:
        """Everything of roll but the rollout itself (models loaded, initial states, controls): what
        is left, a call that only rolls out (so another thread's Python does not hold it up)."""
        index = list(range(len(models))) if index is None else list(index)
        n, threads = len(index), self.options.threads()
        k = min(n, threads * -(-n // (threads * self.wmax)))  # models: a multiple of the threads
        per = -(-n // k)
        with self.base.lock:
            worlds = self.base.worlds(per) if per > 1 and self.base.can_batch else None
        if worlds is None:
            return functools.partial(self._alone, index, models, ps, poses)
        k = -(-n // per)
        batches, wmodels, states = [], [], []
        controls = np.zeros((k, self.nstep, worlds.model.nu))
        for b in range(k):
            mine = index[b * per:(b + 1) * per]
            fill = mine + [mine[-1]] * (per - len(mine))  # the last model is padded with repeats
            with worlds.lock:
                wm = worlds.load([models[i] for i in fill])
                states.append(worlds.initial_state(wm, [poses[i] for i in fill]))
            for slot, i in enumerate(fill):
                for a, u in drive_controls(models[i], ps[i], self.t_mid, self.twin.contract.spin_actuator,
                                           self.twin.contract.drum_joint).items():
                    controls[b, :, worlds.actuator[slot, a]] = u
                for name, u in control_mod.commands(models[i], self.twin.contract.control, ps[i], self.nstep,
                                                    self.dt).items():
                    controls[b, :, worlds.actuator[slot, models[i].actuator(name).id]] = u
            wmodels.append(wm)
            batches.append(_Batch(mine, [models[i] for i in mine], worlds))
        m = worlds.model
        out = (self.buffer((k, self.nstep, mujoco.mj_stateSize(m, FULL))), self.buffer((k, self.nstep, m.nsensordata)))
        state0 = np.array(states)

        def launch():
            with ROLLOUTS:
                state, sens, warnings = rollout(wmodels, state0, controls, threads, self.settle, out)
            return batches, state, sens, warnings

        return launch

    def _alone(self, index, models, ps, poses):
        """The designs each in its own model: the one-model-per-design rollout (MuJoCo's auto-reset on)."""
        mine = [models[i] for i in index]
        with ROLLOUTS:
            state, sens, warnings = rollout_designs(mine, [ps[i] for i in index], self.options, self.nstep,
                                                       self.twin.contract, self.settle, [poses[i] for i in index])
        return [_Batch(index, mine)], state, sens, warnings

    def _array(self, shape: tuple, lend: list | None) -> np.ndarray:
        """An array for the trajectories to be views of: reused (and listed in lend) when the caller
        gives them up before the next chunk, else new."""
        if lend is None:
            return np.empty(shape)
        lend.append(self.buffer(shape))
        return lend[-1]

    def finish(self, ds, ms, ps, models, poses, rolled, lend: list | None = None) -> list[Trajectory]:
        """The chunk's trajectories in order: world batches split per design; a model in which a world
        blew up has its culprits run alone and its other designs run again. lend: see _array."""
        out: list[Trajectory | None] = [None] * len(ds)
        todo = [rolled]
        while todo:
            batches, state, sens, warnings = todo.pop(0)
            stalls = [not np.all(np.diff(state[b][:, 0]) > 0) for b in range(len(batches))]
            unexplained = bool(warnings) and not any(stalls)  # MuJoCo warned and no model shows where
            for b, batch in enumerate(batches):
                n = len(batch.index)
                if batch.worlds is None:
                    trajs = self._trajectories(ds, ms, ps, batch, poses, state, sens, warnings)
                    for i, tr in zip(batch.index, trajs):
                        out[i] = tr
                    continue
                w = batch.worlds
                st = w.states(state[b], n, self._array((n, self.nstep, w.state.shape[1]), lend))
                se = w.sensors(sens[b], n, self._array((n, self.nstep, w.sensordata.shape[1]), lend))
                st[:, :, 0] = self.t + self.dt  # the model's clock; a stall is the model's, judged here
                trajs = self._trajectories(ds, ms, ps, batch, poses, st, se, [])
                huge = np.max(np.abs(st[:, :, 1:]), axis=(1, 2), initial=0.0) > HUGE_STATE
                culprits = {slot for slot, tr in enumerate(trajs) if tr.status == "diverged" or huge[slot]}
                if stalls[b] or unexplained:
                    culprits |= w.named(warnings, n)
                    culprits = culprits or set(range(n))  # no culprit to be seen: every design alone
                elif not culprits or self.base.kind == "plain":  # worlds that share nothing stand as run
                    for i, tr in zip(batch.index, trajs):
                        out[i] = tr
                    continue
                todo.append(self._alone([batch.index[slot] for slot in sorted(culprits)], models, ps, poses))
                rest = [i for slot, i in enumerate(batch.index) if slot not in culprits]
                if rest:
                    todo.append(self.roll(ps, models, poses, rest))
        check_steps(self.twin, out, models, ps, self.options, simulate)
        return out

    def _trajectories(self, ds, ms, ps, batch, poses, state, sens, warnings):
        index = batch.index
        return trajectories(self.twin, [ds[i] for i in index], [ms[i] for i in index], [ps[i] for i in index],
                                 batch.models, [poses[i] for i in index], state, sens, warnings, self.t,
                                 self.commands, self.detail)


Chunk = tuple[Sequence[Design], Sequence[Machine], Sequence[SpinProfile]]


def chunks_of(designs, machines, profiles, size: int) -> Iterator[Chunk]:
    """Consecutive slices of size designs (with their machines and profiles)."""
    for start in range(0, len(designs), size):
        yield designs[start:start + size], machines[start:start + size], profiles[start:start + size]


def stream(twin: TwinModel, chunks: Iterable[Chunk], options: SimOptions, detail: str = "full",
           reuse: bool = False) -> Iterator[list[Trajectory]]:
    """Each chunk's trajectories, in order. A chunk is (designs, machines, profiles) of one length
    (twin.core.runs.Runs), at most options.chunk designs; chunks are taken as needed, so a
    sweep of any size stays in bounded memory (IN_FLIGHT chunks at a time).

    Three stages overlap: a worker thread prepares the chunk after next (its design models: Python),
    another rolls out the next one (the rollout releases the GIL), and this thread post-processes
    the current one (and the caller uses it), so the rollout threads run back to back.

    reuse: the caller is done with a chunk's trajectories when it asks for the next one, so their
    arrays serve again (fresh ones would cost page faults every chunk)."""
    runs: dict[int, _Run] = {}  # by steps per run: one time base each

    def prepare(chunk):
        ds, ms, ps = (list(x) for x in chunk)
        dt = options.timestep(twin)
        nstep = int(round(ps[0].duration_s / dt)) + 1
        if nstep not in runs:
            runs[nstep] = _Run(twin, options, detail, nstep, dt, ds[0], ms[0])
        run = runs[nstep]
        models, poses = run.prepare(ds, ms)
        return run, ds, ms, ps, models, poses, run.stage(ps, models, poses)

    def roll(prepared):
        run, ds, ms, ps, models, poses, launch = prepared
        return run, ds, ms, ps, models, poses, launch()

    def finish(rolled):
        run, ds, ms, ps, models, poses, results = rolled
        lend = [] if reuse else None
        trajs = run.finish(ds, ms, ps, models, poses, results, lend)
        run.release(models)
        if results[0][0].worlds is not None:  # the trajectories hold copies of these, not views
            run.give_back(results[1:3])
        return trajs, run, lend

    def finished(rolled):
        trajs, run, lend = finish(rolled)
        yield trajs
        if lend:
            run.give_back(lend)

    chunks = iter(c for c in chunks if len(c[0]))
    ahead = [c for c in (next(chunks, None), next(chunks, None)) if c is not None]
    if len(ahead) < 2:  # one chunk: nothing to overlap, no threads to start
        for chunk in ahead:
            yield from finished(roll(prepare(chunk)))
        return
    chunks = itertools.chain(ahead, chunks)
    with (concurrent.futures.ThreadPoolExecutor(1, thread_name_prefix="twin-prepare") as preparing,
          concurrent.futures.ThreadPoolExecutor(1, thread_name_prefix="twin-rollout") as rolling):
        queue: collections.deque = collections.deque()

        def feed() -> None:
            chunk = next(chunks, None)
            if chunk is not None:
                prepared = preparing.submit(prepare, chunk)
                queue.append(rolling.submit(lambda: roll(prepared.result())))

        try:
            for _ in range(IN_FLIGHT):
                feed()
            while queue:
                rolled = queue.popleft().result()
                feed()
                yield from finished(rolled)
        finally:
            for future in queue:
                future.cancel()


def simulate(twin: TwinModel, designs, machines, profiles, options: SimOptions,
             progress: Callable[[int], None] | None = None, detail: str = "full") -> list[Trajectory]:
    """The engine as a runner: every run (inputs already broadcast to one length), each trajectory
    complete (detail "drive": what a drive record reads, twin.sim.trajectories); runs outside the step
    envelope are checked at half the step on this engine."""
    out: list[Trajectory] = []
    for trajs in stream(twin, chunks_of(designs, machines, profiles, options.chunk), options, detail):
        out += trajs
        if progress:
            progress(len(trajs))
    return out
