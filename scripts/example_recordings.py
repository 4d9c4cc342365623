"""Example rerun recordings in recordings/ (git-ignored), and how long each took to record.

    .venv/bin/python scripts/example_recordings.py [--out recordings] [--only simulation,...] [--quick]

simulation.rrd       the paper's design, 12 s spin-up at 5 ms (2401 samples)
simulation_1khz.rrd  the same at 1 ms (12001 samples: the issue's "12 s at 1 kHz")
diverged.rrd         k = 1e9 N/m: RK4 at 5 ms blows up; the recording says DIVERGED
optimization.rrd     a small GA (f3, paper levels) with populations and the best design's run
nsga2.rrd            a small NSGA-II run (transient, steady) with the Pareto front per generation
sweep.rrd            `twin sweep --lhs 64 --record`: one population (generation 0) and the best run
measurement.rrd      a synthetic accelerometer record, its estimate, the truth, the twin through the same
                     chain and the twin's exact motion

Open any of them with `rerun recordings/<name>.rrd`. Times printed are for the record_* call
alone (the simulation before it is not counted; for sweep.rrd the whole `twin sweep` command);
each is the best of --repeat runs. --quick: every kind once, the GA runs 4 designs x 2 generations,
the sweep 8 designs (seconds, for the tests; the numbers are not docs/recordings.md's).
"""

from __future__ import annotations

import argparse
import contextlib
import io
import time
from pathlib import Path

import numpy as np

from twin import load_model, preset, simulate
from twin.evaluation.local import evaluate
from twin.core.metrics import Windows, compute_metrics
from twin.core.profiles import RPM, SpinProfile
from twin.recording import record_measurement, record_optimization, record_simulation
from twin.sim.simulation import SimOptions

ROOT = Path(__file__).resolve().parents[1]
KINDS = ("simulation", "simulation_1khz", "diverged", "optimization", "nsga2", "sweep", "measurement")
GA_PROFILE = SpinProfile(duration_s=6.0)  # a shorter run keeps the example GA quick
GA_WINDOWS = Windows(transient=(0.0, 4.0), steady=(5.0, 6.0))


def timed(repeat: int, fn) -> float:
    best = float("inf")
    for _ in range(repeat):
        t0 = time.perf_counter()
        fn()
        best = min(best, time.perf_counter() - t0)
    return best


def simulation(twin, out: Path, repeat: int, dt: float, name: str) -> str:
    traj = simulate(twin, preset("paper"), options=SimOptions(timestep_s=dt))[0]
    w = Windows()
    m = compute_metrics(traj, w)
    s = timed(repeat, lambda: record_simulation(out / name, twin, traj, m, w))
    return f"{name:<20} {len(traj.t):6d} samples  {s:.3f} s  {(out / name).stat().st_size / 1e6:.1f} MB"


def diverged(twin, out: Path, repeat: int) -> str:
    traj = simulate(twin, preset("paper").replace(k=1e9))[0]
    s = timed(repeat, lambda: record_simulation(out / "diverged.rrd", twin, traj, None, Windows()))
    return f"{'diverged.rrd':<20} {len(traj.t):6d} samples  {s:.3f} s  status {traj.status}"


def _ga(twin, settings):
    from twin.core import space
    from twin.studies.optimize import optimize

    sp = space.paper()
    res = optimize(twin, sp, settings, profile=GA_PROFILE, windows=GA_WINDOWS)
    # GAResult.populations hold the genotype rows (the searched genes): record wants k c xs zs xd zd.
    population = [(np.array([d.as_tuple() for d in sp.designs(rows)]), fit) for rows, fit in res.populations]
    best = simulate(twin, res.best_design, profile=GA_PROFILE)[0]
    return res, population, best


def optimization(twin, out: Path, repeat: int, quick: bool = False) -> str:
    from twin.studies.optimize import GASettings

    budget = dict(population=4, generations=2) if quick else dict(population=16, generations=8)
    res, population, best = _ga(twin, GASettings(**budget, seed=1, mode="paper"))  # docs/recordings.md numbers
    history = [g.as_dict() for g in res.history]
    s = timed(repeat, lambda: record_optimization(out / "optimization.rrd", history, best, res.best_metrics, twin,
                                                  GA_WINDOWS, population))
    return f"{'optimization.rrd':<20} {len(history):6d} generations  {s:.3f} s  best f3 {res.best_fitness:.4g}"


def nsga2(twin, out: Path, repeat: int, quick: bool = False) -> str:
    from twin.studies.optimize import OBJECTIVES, GASettings, pareto_mask

    objectives = ("transient", "steady")
    budget = dict(population=4, generations=2) if quick else dict(population=16, generations=6)
    res, population, best = _ga(twin, GASettings(**budget, seed=2, objectives=objectives, mode="paper"))
    # Each generation's front among its living members (one batched evaluation for all of them).
    from twin.core.design import FIELDS, Design
    designs = [Design.of(FIELDS, row) for d, _ in population for row in d]
    metrics = evaluate(twin, designs, profile=GA_PROFILE, windows=GA_WINDOWS)
    fronts, i = [], 0
    for d, _ in population:
        ms = metrics[i:i + len(d)]
        i += len(d)
        obj = np.array([[OBJECTIVES[o][1](m) for o in objectives] for m in ms if m.feasible])
        fronts.append(obj[pareto_mask(obj)] if len(obj) else np.empty((0, 2)))
    history = [g.as_dict() for g in res.history]
    names = tuple(OBJECTIVES[o][0] for o in objectives)
    s = timed(repeat, lambda: record_optimization(out / "nsga2.rrd", history, best, res.best_metrics, twin, GA_WINDOWS,
                                                  population, fronts, objective_names=names))
    return f"{'nsga2.rrd':<20} {len(history):6d} generations  {s:.3f} s  last front {len(fronts[-1])} designs"


def sweep(out: Path, repeat: int, n: int = 64) -> str:
    from twin.cli import main as twin_cli

    argv = ["sweep", "--lhs", str(n), "--seed", "1", "--duration", str(GA_PROFILE.duration_s),
            "--transient", "%g:%g" % GA_WINDOWS.transient, "--steady", "%g:%g" % GA_WINDOWS.steady,
            "--out", str(out / "sweep.csv"), "--overwrite", "--no-progress", "--record", str(out / "sweep.rrd")]
    with contextlib.redirect_stdout(io.StringIO()), contextlib.redirect_stderr(io.StringIO()):
        s = timed(repeat, lambda: twin_cli(argv))
    return f"{'sweep.rrd':<20} {n:6d} designs  {s:.3f} s  (the whole twin sweep command)"


def measurement(twin, out: Path, repeat: int) -> str:
    from twin.measurement.sensor import synthesize
    from twin.measurement.validate import validate

    syn = synthesize(twin, profile=SpinProfile(kind="updown", duration_s=20.0))  # the paper's rig, 300 Hz
    val = validate(syn.record, twin)  # estimate, then the twin driven by the estimated speed profile
    est, rec, pred = val.estimate, syn.record, val.trajectory
    t0 = float(rec.t[0])
    truth = dict(t=rec.t, x=syn.x_m, z=syn.z_m, rpm=syn.rpm)
    te = val.twin_estimate  # the twin's accelerometer through the same chain: what twin validate compares
    refs = {"twin through the chain": dict(t=te.t, x=te.x_m, z=te.z_m, rpm=te.rpm),
            "twin exact": dict(t=pred.t + t0, x=pred.x, z=pred.z, rpm=pred.spin / RPM)}
    s = timed(repeat, lambda: record_measurement(out / "measurement.rrd", est.t, rec.acc, est.acc_filtered, est.x_m,
                                                 est.z_m, est.rpm, truth=truth, references=refs))
    return f"{'measurement.rrd':<20} {len(rec.t):6d} samples  {s:.3f} s"


def main(argv=None) -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--out", default=str(ROOT / "recordings"), help="directory for the .rrd files")
    ap.add_argument("--only", default=",".join(KINDS), help=f"comma-separated subset of {','.join(KINDS)}")
    ap.add_argument("--repeat", type=int, default=3, help="record each file this many times, report the best")
    ap.add_argument("--quick", action="store_true", help="every kind once, tiny GA and sweep (seconds, for the tests)")
    args = ap.parse_args(argv)
    if args.quick:
        args.repeat = 1
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    only = args.only.split(",")
    unknown = sorted(set(only) - set(KINDS))
    if unknown:
        ap.error(f"unknown kinds {', '.join(unknown)}")
    twin = load_model()
    jobs = {
        "simulation": lambda: simulation(twin, out, args.repeat, 0.005, "simulation.rrd"),
        "simulation_1khz": lambda: simulation(twin, out, args.repeat, 0.001, "simulation_1khz.rrd"),
        "diverged": lambda: diverged(twin, out, args.repeat),
        "optimization": lambda: optimization(twin, out, args.repeat, args.quick),
        "nsga2": lambda: nsga2(twin, out, args.repeat, args.quick),
        "sweep": lambda: sweep(out, args.repeat, 8 if args.quick else 64),
        "measurement": lambda: measurement(twin, out, args.repeat),
    }
    for kind in KINDS:
        if kind in only:
            print(jobs[kind](), flush=True)


if __name__ == "__main__":
    main()
