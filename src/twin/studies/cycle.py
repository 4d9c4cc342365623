"""The spin cycle on the twin: plateau, estimate, decision, spin, for one load or a population.

The twin is the plant. For every load still undecided a policy (twin.studies.policy) may measure:
the measurement run (the drive's plateau and ramp, twin.measurement.drive.measurement_profile, gravity
on) is simulated for all of them in one batched call, read through the drive's sensor (noise seeded
per load and try) and estimated with the bias corrected on the twin (twin.measurement.unbalance,
its runs batched too). The policy then picks each load's top speed from the machine's safe map, or
redistributes it (the laundry falls anew, drawn from the load's own stream) and it is measured again.
At last every load spins: a run from rest to its top speed through the envelope's own spin profile
(the twin's model options, as `twin envelope` runs it), all in one batched evaluation, whose
metrics say whether it walked, lifted a foot or struck the cabinet.

Runs are cached by what they depend on (a load's measurement by its unbalance and noise seed, its
spin by its unbalance and top speed), so that policies compared or tuned on one Plant share them.
"""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Sequence

import numpy as np

from twin.core.design import Design
from twin.core.errors import InputError
from twin.core.machine import Machine
from twin.core.metrics import Metrics, Windows
from twin.core.profiles import SpinProfile
from twin.measurement import unbalance as ub
from twin.measurement.drive import DriveSensor, DrumInertia, drive_step, measurement_profile, record_of
from twin.model.twin_model import TwinModel
from twin.sim.simulation import SimOptions
from twin.studies import envelope as env_mod
from twin.studies.policy import Laundry, Load, Policy, SafeMap, stream

TUMBLE_S = 30.0  # s a redistribution tumbles the laundry before it is measured again (an estimate)
LIFT_MM = 0.1  # a foot that rises more than this has lifted (twin.core.metrics.LIFT_THRESHOLD_MM)


@dataclasses.dataclass(frozen=True)
class Measured:
    """A load's measurement: the estimate (None when its record was refused, with why)."""

    load: Load
    seed: int
    estimate: ub.UnbalanceEstimate | None
    refused: str = ""

    @property
    def mass_kg(self) -> float:
        return self.estimate.unbalance_kg if self.estimate is not None else math.inf

    @property
    def sigma_kg(self) -> float:
        return self.estimate.unbalance_kg_sigma if self.estimate is not None else 0.0


@dataclasses.dataclass(frozen=True)
class Spin:
    """A load's spin to top_rpm and what it did: its metrics and why it was not safe (empty: it was)."""

    load: Load
    top_rpm: float
    metrics: Metrics | None
    problems: tuple[str, ...]

    @property
    def walked(self) -> bool:
        return any(p in ("steps", "walks", "turns") for p in self.problems)

    @property
    def lifted(self) -> bool:
        return "lifts" in self.problems

    @property
    def struck(self) -> bool:
        return "clearance" in self.problems


def spin_problems(m: Metrics, clearance_mm: float) -> tuple[str, ...]:
    """The envelope's reasons (steps, walks, turns, clearance, a status) and, on feet, lifts."""
    out = env_mod.problems(m, clearance_mm)
    if m.extra.get("lifted") or m.extra.get("lift_margin_N", 1.0) <= 0:
        out = out + ("lifts",)
    return out


class Plant:
    """The twin as the spin cycle's plant: its measurement, its spins, and the safe map policies read.

    spin_profile: the spin's drive (its rpm replaced by each top speed; default the paper's ramp),
    the envelope's; plateau_rpm: the measurement's plateau (measurement: the whole measurement run
    instead, default measurement_profile(plateau_rpm)); sensor: the drive's (seed: the first
    load's noise; load i's try k reads with seed + 1000 k + i); safe: the policy's envelope (None:
    computed by safe_map when first needed, on the default grid); correction: "table" (the bias
    table of the measurement on this machine, computed once: twin.measurement.unbalance.BiasTable,
    what firmware would hold; table_masses_kg its unbalances) or "runs" (the twin's runs per record,
    as `twin unbalance` corrects).
    """

    def __init__(self, twin: TwinModel, design: Design | None = None, machine: Machine | None = None,
                 spin_profile: SpinProfile | None = None, plateau_rpm: float = 90.0,
                 sensor: DriveSensor | None = None, options: SimOptions | None = None,
                 safe: SafeMap | None = None, clearance_mm: float | None = None, correction: str = "table",
                 measurement: SpinProfile | None = None, table_masses_kg: Sequence[float] = ub.TABLE_MASSES_KG):
        self.twin = twin
        self.design = twin.check_design(design or twin.design)
        self.machine = machine or twin.machine
        self.spin_profile = spin_profile or SpinProfile()
        if self.spin_profile.kind == "table":
            raise InputError("the cycle's spin sets the top speed of a ramp or updown profile, not a table")
        self.measurement = measurement or measurement_profile(plateau_rpm=plateau_rpm)
        plateau_rpm = self.measurement.plateau_rpm if self.measurement.plateau_rpm is not None else plateau_rpm
        self.table_masses_kg = tuple(table_masses_kg)
        self.sensor = sensor or DriveSensor()
        self.options = options or SimOptions()
        self.clearance_mm = clearance_mm if clearance_mm is not None else env_mod.clearance_of(twin)[0]
        self._safe = safe
        if correction not in ("table", "runs"):
            raise InputError(f"correction must be 'table' or 'runs', got {correction!r}")
        self.correction = correction
        self._table: ub.BiasTable | None = None
        self._measured: dict[tuple[Load, int], Measured] = {}
        self._spins: dict[tuple[Load, float], Spin] = {}
        stick = ub.sticking_rpm(self.machine.unbalance_radius_m, float(np.linalg.norm(twin.gravity_vector(True))))
        if plateau_rpm < stick:
            raise InputError(f"the measurement's plateau at {plateau_rpm:g} rpm lies below the speed at which the "
                             f"laundry sticks to the drum ({stick:.4g} rpm at r = {self.machine.unbalance_radius_m:g} m)")

    def machine_of(self, load: Load) -> Machine:
        return self.machine.replace(unbalance_mass_kg=load.mass_kg, unbalance_angle_rad=load.angle_rad,
                                    unbalance_offset_m=load.offset_m)

    # -- the policy's envelope ---------------------------------------------------------------------------
    def safe_map(self, masses_kg: Sequence[float] = tuple(round(0.1 * i, 10) for i in range(1, 21)),
                 rpms: Sequence[float] = env_mod.DEFAULT_RPMS, offsets_m: Sequence[float] = (0.0,),
                 angles_rad: Sequence[float] | None = None, progress=None) -> SafeMap:
        """The envelope the policies read (computed once): cells whose runs have none of spin_problems
        (the envelope's reasons, and a foot that lifted) at every axial offset and starting angle of
        the unbalance given (neither is in the drive's signals; angles_rad None: the machine's own), on
        the spin profile, one batched evaluation per (offset, angle)."""
        if self._safe is None:
            angles = (self.machine.unbalance_angle_rad,) if angles_rad is None else tuple(angles_rad)
            envs = [env_mod.envelope(self.twin, self.design,
                                     self.machine.replace(unbalance_offset_m=ey, unbalance_angle_rad=a),
                                     self.spin_profile, masses_kg, rpms, self.clearance_mm, options=self.options,
                                     progress=progress) for ey in offsets_m for a in angles]
            where = ", ".join(f"{ey:+g} m" for ey in offsets_m)
            turns = ", ".join(f"{math.degrees(a):.0f}" for a in angles)
            self._safe = SafeMap.of(envs, f"twin envelope on {self.twin.where}, axial offsets {where}, starting "
                                          f"angles {turns} deg",
                                    safe=lambda m, clearance: not spin_problems(m, clearance))
        return self._safe

    # -- measuring --------------------------------------------------------------------------------------
    def measure(self, loads: Sequence[Load], seeds: Sequence[int]) -> list[Measured]:
        """Each load's measurement with its noise seed, the new ones simulated and estimated in batches."""
        todo = [(ld, s) for ld, s in dict.fromkeys(zip(loads, seeds)) if (ld, s) not in self._measured]
        if todo:
            opts = dataclasses.replace(self.options, gravity=True, check_step="never")
            opts, every = drive_step(self.twin, opts, self.sensor.fs_hz, self.design, self.machine)
            from twin.sim.simulation import simulate

            trajs = simulate(self.twin, self.design, [self.machine_of(ld) for ld, _ in todo], self.measurement, opts,
                             detail="drive")
            g = float(np.linalg.norm(self.twin.gravity_vector(True)))
            raws, where = [], []
            inertia = DrumInertia.of(self.twin, self.design, self.machine)  # every load's check reads its line
            for (ld, s), traj in zip(todo, trajs):
                if not traj.ok:
                    self._measured[ld, s] = Measured(ld, s, None, f"measurement run {traj.status}: {traj.message}")
                    continue
                record, _ = record_of(traj, dataclasses.replace(self.sensor, seed=s), every)
                record = dataclasses.replace(record, source=f"load {ld.mass_kg:.3f} kg, seed {s}")
                try:
                    raw = ub.raw_estimate(record, self.machine.unbalance_radius_m, g)
                    ub.check_units(raw, self.twin, self.design, self.machine, inertia)
                except InputError as e:
                    self._measured[ld, s] = Measured(ld, s, None, str(e))
                    continue
                raws.append(raw)
                where.append((ld, s))
            if raws:
                ests = (self.bias_table().correct(raws) if self.correction == "table" else
                        ub.correct(raws, self.twin, self.design, self.machine, self.options, self.sensor))
                for key, est in zip(where, ests):
                    self._measured[key] = Measured(key[0], key[1], est)
        return [self._measured[ld, s] for ld, s in zip(loads, seeds)]

    def bias_table(self) -> ub.BiasTable:
        """The measurement's bias table on this machine (computed once)."""
        if self._table is None:
            self._table = ub.BiasTable.compute(self.twin, self.design, self.machine, self.measurement,
                                               self.table_masses_kg, self.options, self.sensor)
        return self._table

    # -- spinning ---------------------------------------------------------------------------------------
    def spin(self, loads: Sequence[Load], tops: Sequence[float]) -> list[Spin | None]:
        """Each load's spin to its top speed (None for a top speed of 0: no spin), new ones in one batch."""
        from twin.evaluation.local import evaluate

        todo = [(ld, r) for ld, r in dict.fromkeys(zip(loads, tops)) if r > 0 and (ld, r) not in self._spins]
        if todo:
            profiles = [self.spin_profile.replace(rpm=r) for _, r in todo]
            windows = Windows.for_profile(self.spin_profile)
            got = evaluate(self.twin, [self.design] * len(todo), [self.machine_of(ld) for ld, _ in todo], profiles,
                           windows, self.options)
            for (ld, r), m in zip(todo, got):
                self._spins[ld, r] = Spin(ld, r, m, spin_problems(m, self.clearance_mm))
        return [self._spins[ld, r] if r > 0 else None for ld, r in zip(loads, tops)]

    def seed(self, load_index: int, try_index: int) -> int:
        return int(self.sensor.seed + 1000 * try_index + load_index)


@dataclasses.dataclass(frozen=True)
class Cycle:
    """One load's cycle: each measurement (the load and its estimate; empty for the fixed and oracle
    policies), the load that spun, its top speed (0: none) and the spin."""

    first: Load
    measured: tuple[Measured, ...]
    loads: tuple[Load, ...]
    top_rpm: float
    spin: Spin | None
    redistributions: int
    time_redistributing_s: float

    @property
    def final(self) -> Load:
        return self.loads[-1]

    def as_dict(self) -> dict:
        out = {"load": dataclasses.asdict(self.first), "spun_load": dataclasses.asdict(self.final),
               "top_rpm": self.top_rpm, "redistributions": self.redistributions,
               "time_redistributing_s": self.time_redistributing_s,
               "measurements": [{"load": dataclasses.asdict(m.load), "seed": m.seed,
                                 "unbalance_kg": m.estimate.unbalance_kg if m.estimate else None,
                                 "unbalance_kg_sigma": m.estimate.unbalance_kg_sigma if m.estimate else None,
                                 "inertia_kg_m2": m.estimate.inertia_kg_m2 if m.estimate else None,
                                 "refused": m.refused or None} for m in self.measured]}
        if self.spin is not None:
            m = self.spin.metrics
            out["spin"] = {"problems": list(self.spin.problems), "walked": self.spin.walked, "lifted": self.spin.lifted,
                           "struck": self.spin.struck, "status": m.status, "stepping_margin_N": m.stepping_margin_N,
                           "excursion_mm": env_mod.excursion_mm(m),
                           **{k: m.extra[k] for k in ("foot_lift_mm", "cabinet_slide_mm", "lift_margin_N") if k in m.extra}}
        return out


@dataclasses.dataclass(frozen=True)
class Population:
    """A policy's cycles over a population of loads, and what they add up to."""

    policy: Policy
    cycles: tuple[Cycle, ...]
    safe_source: str

    def summary(self) -> dict:
        spins = [c.spin for c in self.cycles if c.spin is not None]
        n = len(self.cycles)
        tops = np.array([c.top_rpm for c in self.cycles])
        return {"loads": n, "spins": len(spins), "no_spin": n - len(spins),
                "walked": sum(s.walked for s in spins), "lifted": sum(s.lifted for s in spins),
                "struck": sum(s.struck for s in spins), "not_ok": sum(s.metrics.status != "ok" for s in spins),
                "mean_top_rpm": float(tops.mean()) if n else math.nan,
                "redistributions": int(sum(c.redistributions for c in self.cycles)),
                "mean_time_redistributing_s": float(np.mean([c.time_redistributing_s for c in self.cycles])) if n else 0.0}

    def as_dict(self) -> dict:
        return {"policy": dataclasses.asdict(self.policy), "safe_map": self.safe_source, "summary": self.summary(),
                "cycles": [c.as_dict() for c in self.cycles]}


def run_cycles(plant: Plant, policy: Policy, loads: Sequence[Load], laundry: Laundry | None = None,
               seed: int = 0) -> Population:
    """The policy's cycle for every load (see the module): measurements, decisions and redistributions
    round by round for all undecided loads at once, then every spin in one batch. laundry: what a
    redistribution draws (load i's k-th draw from stream(seed, i, k)); default Laundry()."""
    laundry = laundry or Laundry()
    safe = plant.safe_map() if policy.kind != "fixed" else None
    n = len(loads)
    current = list(loads)
    history: list[list[Load]] = [[ld] for ld in loads]
    measured: list[list[Measured]] = [[] for _ in loads]
    tries = [0] * n
    tops = [0.0] * n
    active = list(range(n))
    while active:
        if policy.measures:
            got = plant.measure([current[i] for i in active], [plant.seed(i, tries[i]) for i in active])
        undecided = []
        for k, i in enumerate(active):
            if policy.measures:
                measured[i].append(got[k])
                mass, sigma = got[k].mass_kg, got[k].sigma_kg
            else:
                mass, sigma = current[i].mass_kg, 0.0
            top, again = policy.decide(safe, mass, sigma, policy.tries - tries[i])
            tops[i] = top
            if again:
                tries[i] += 1
                current[i] = laundry.draw(stream(seed, i, tries[i]))
                history[i].append(current[i])
                undecided.append(i)
        active = undecided
    spins = plant.spin(current, tops)
    per_try = TUMBLE_S + plant.measurement.duration_s
    cycles = tuple(Cycle(loads[i], tuple(measured[i]), tuple(history[i]), tops[i], spins[i], tries[i],
                         tries[i] * per_try) for i in range(n))
    return Population(policy, cycles, safe.source if safe is not None else "none (fixed top speed)")


def run_cycle(plant: Plant, policy: Policy, load: Load, laundry: Laundry | None = None, seed: int = 0) -> Cycle:
    """One load's cycle."""
    return run_cycles(plant, policy, [load], laundry, seed).cycles[0]


# What else `twin envelope --json` writes beside what the cycle reads (twin.studies.envelope.Envelope.as_dict, cli.envelope)
ENVELOPE_OTHER_KEYS = {"clearance_source", "max_safe_rpm", "unsafe_below_rpm", "definition", "model", "windows",
                       "integrator"}


def load_envelope(path, design: Design, machine: Machine) -> tuple[SafeMap, SpinProfile, float]:
    """A `twin envelope --json` file as (the safe map, the spin profile it ran, its clearance in mm); it
    must be of this design and of this machine but for the unbalance (InputError naming what differs)."""
    import json
    from pathlib import Path

    p = Path(path)
    where = f"envelope {str(p)!r}"
    try:
        data = json.loads(p.read_text(encoding="utf-8"))
    except OSError as e:
        raise InputError(f"cannot read {where}: {e.strerror}") from None
    except (UnicodeDecodeError, json.JSONDecodeError) as e:
        raise InputError(f"{where} is not a twin envelope JSON file ({' '.join(str(e).split())})") from None
    need = ("unbalance_kg", "rpm", "grid", "design", "machine", "profile", "clearance_mm")
    if not isinstance(data, dict):
        raise InputError(f"{where} is not a JSON object: write it with `twin envelope --json`")
    missing = [k for k in need if k not in data]
    if missing:
        raise InputError(f"{where} lacks {', '.join(missing)}: write it with `twin envelope --json`")
    unknown = sorted(set(data) - set(need) - ENVELOPE_OTHER_KEYS)
    if unknown:
        raise InputError(f"{where} has key(s) {', '.join(unknown)} that `twin envelope --json` does not write")
    for cell in data["grid"]:
        if not isinstance(cell, dict) or not {"unbalance_kg", "rpm", "safe"} <= set(cell):
            raise InputError(f"{where}: a grid cell lacks unbalance_kg, rpm or safe: {cell!r}")
    theirs = {k: float(v) for k, v in data["design"].items()}
    if theirs != {k: float(v) for k, v in design.as_dict().items()}:
        raise InputError(f"{where} is of the design {theirs}, not this run's {design.as_dict()}")
    other = {k: v for k, v in machine.as_dict().items() if k not in ("unbalance_mass_kg", "unbalance_offset_m")}
    diff = [k for k, v in other.items() if not math.isclose(float(data["machine"].get(k, math.nan)), v, rel_tol=1e-9)]
    if diff:
        theirs_m = data["machine"]
        raise InputError(f"{where} is of another machine ({', '.join(f'{k} {theirs_m.get(k)}' for k in diff)}; "
                         f"this run's: {', '.join(f'{k} {other[k]:g}' for k in diff)})")
    masses, rpms = [float(x) for x in data["unbalance_kg"]], [float(x) for x in data["rpm"]]
    safe = np.zeros((len(masses), len(rpms)), bool)
    for cell in data["grid"]:
        try:
            safe[masses.index(float(cell["unbalance_kg"])), rpms.index(float(cell["rpm"]))] = bool(cell["safe"])
        except (ValueError, TypeError):
            raise InputError(f"{where}: the grid cell {cell!r} is not on its unbalance_kg x rpm grid") from None
    prof = {k: v for k, v in data["profile"].items() if k in ("kind", "rpm", "tau_s", "duration_s", "down_at_s",
                                                               "tau_down_s", "plateau_rpm", "plateau_s")}
    if prof.get("kind") == "table":
        raise InputError(f"{where} ran a table profile; the cycle sets the top speed of a ramp or updown")
    return (SafeMap(tuple(masses), tuple(rpms), safe, f"{p}"), SpinProfile(**prof), float(data["clearance_mm"]))
