"""The unbalance from the drive's own signals, and the spin-cycle controller that uses it: docs/unbalance.md.

    python scripts/oob_study.py [--quick] [--part estimate|policies|drive|all] [--figures docs] [--json FILE]

Part 1, the estimate: over unbalance mass x plateau speed, each with several noise seeds of the
default drive sensor (0.1 N m torque noise, 12 bits over +-50 N m; 144 Hall edges per turn, speed
to 0.1 rpm; 200 Hz), the drive record of the twin's measurement (plateau 8 s, ramp 2 s towards
+60 rpm, gravity on) is estimated as `twin unbalance` does (the bias corrected by the twin's runs at
the estimate): the raw fit's bias (the suspension's), the corrected error and its RMS over the seeds,
the uncertainty the estimate states, the inertia's. On washer2d (the rig machine) over the full grid,
on the other planar models and washer3d_floor over a coarser one.

Part 2, the policies: a population of loads (uniform 0.1 to 2 kg at random angles; on
washer3d_floor also uniform over +-0.15 m along the drum, the safe map there at the offsets -0.15, 0,
+0.15 m and --safe-angles starting angles) through three policies on the twin as the
plant: a fixed top speed (1000 rpm), the envelope read with the true unbalance (the oracle), and the
envelope read with the drive's estimate (margin 5 %, 2 sigma, redistribute below 1000 rpm, up to 3
times): spins that walk (break the stepping criterion, or move the cabinet on its feet), lift a foot
or strike the cabinet (tub beyond its 25 mm clearance), the mean top speed, the time spent
redistributing (30 s of tumbling plus the 10 s measurement each time). Then the estimate-driven
policy's margin as a design variable: the mean top speed and the unsafe spins over a few margins.
Timings: one cycle, and each population, with the machine's load average beside them.

Part 3, the drive's speed loop (--part drive): part 1's estimate on washer2d's full
grid with a soft PI speed loop (speed_kp_Nms 13, speed_ki_Nm 240: about 4 Hz, where the model's own
servo is stiff), its records corrected on that machine; and on the coarse grid corrected on the
model's own servo (a twin that does not know the machine's loop). Beside the estimate: the torque's
own once-per-turn ripple over the unbalance's weight (what a fit that leaves the drum's J w' in
reads), and the speed's once-per-turn ripple.

Prints markdown tables; --figures writes unbalance_estimate.png, unbalance_bias.png and
unbalance_policies.png there; --quick runs a small subset (for the tests).
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import math
import os
import time
from pathlib import Path

import numpy as np

from twin import SimOptions, load_model
from twin.core.output import atomic_write_bytes, atomic_write_text
from twin.measurement.drive import DriveSensor, drive_step, measurement_profile, record_of, truth_of
from twin.measurement.unbalance import correct, raw_estimate
from twin.model.twin_model import default_machine
from twin.studies.cycle import Plant, run_cycle, run_cycles
from twin.studies.policy import Laundry, Load, Policy

FULL = dict(masses=(0.1, 0.2, 0.3, 0.5, 0.75, 1.0, 1.25, 1.5, 1.75, 2.0), plateaus=(60, 70, 80, 90, 100, 110, 120),
            seeds=5)
COARSE = dict(masses=(0.1, 0.2, 0.5, 1.0, 2.0), plateaus=(60, 90, 120), seeds=3)
ESTIMATE_MODELS = {"washer2d": FULL, "washer2d_floor": COARSE, "washer2d_semiactive": COARSE,
                   "washer2d_feedback": COARSE, "washer2d_sidemotor": COARSE, "washer3d_floor": COARSE}
QUICK_MODELS = {"washer2d": dict(masses=(0.5,), plateaus=(90,), seeds=2)}
PI_LOOP = dict(speed_kp_Nms=13.0, speed_ki_Nm=240.0)  # a soft PI speed loop, about 4 Hz on washer2d's drum
# part 3's runs: (the rows' label, the grid, the drive the records are made with, the drive the correction runs)
DRIVE_RUNS = (("washer2d, PI loop", FULL, PI_LOOP, None),
              ("washer2d, PI loop, corrected on the model's servo", COARSE, PI_LOOP, {}))
QUICK_DRIVE_RUNS = (("washer2d, PI loop", QUICK_MODELS["washer2d"], PI_LOOP, None),)
LOADS = 200
POLICY_SEED = 1
MARGINS = (0.0, 0.02, 0.05, 0.1, 0.2)
# washer3d_floor's feet lift and land again: as scripts/walking3d.py, its spins run at 2.5 ms without the
# step check (which compares contact peaks that depend on the step); its measurement runs as every drive
# record does (a step that resolves the spin servo).
FLOOR3D_OPTIONS = SimOptions(timestep_s=0.0025, check_step="never")


def load_average() -> str:
    try:
        return f"{os.getloadavg()[0]:.1f}"
    except OSError:
        return "n/a"


# -- part 1: the estimate -----------------------------------------------------------------------------
def estimate_grid(name: str, grid: dict, drive: dict | None = None, corrected_on: dict | None = None,
                  label: str | None = None) -> list[dict]:
    """Every (mass, plateau, seed) record of one model, estimated as `twin unbalance` does. drive: the
    machine's drive values the records are made with (its speed loop), corrected_on: those the correction
    runs with (default: drive's); label: the rows' model name (default the model's)."""
    twin = load_model(name)
    machine = default_machine(twin).replace(**(drive or {}))
    correction_machine = default_machine(twin).replace(**((drive or {}) if corrected_on is None else corrected_on))
    design = twin.design
    sensor = DriveSensor()
    options = SimOptions()
    g = float(np.linalg.norm(twin.gravity_vector(True)))
    rows = []
    from twin.sim.simulation import simulate

    for p in grid["plateaus"]:
        profile = measurement_profile(plateau_rpm=float(p))
        machines = [machine.replace(unbalance_mass_kg=m) for m in grid["masses"]]
        opts, every = drive_step(twin, dataclasses.replace(options, gravity=True, check_step="never"), sensor.fs_hz,
                                 design, machine)
        trajs = simulate(twin, design, machines, profile, opts, detail="drive")
        raws, keys = [], []
        for m, traj in zip(machines, trajs):
            if not traj.ok:
                print(f"  {name} {p} rpm {m.unbalance_mass_kg} kg: measurement run {traj.status}: {traj.message}")
                continue
            truth = truth_of(twin, design, m)
            for seed in range(grid["seeds"]):
                rec, _ = record_of(traj, dataclasses.replace(sensor, seed=seed), every)
                raws.append(raw_estimate(rec, machine.unbalance_radius_m, g))
                keys.append((m.unbalance_mass_kg, seed, truth))
        ests = correct(raws, twin, design, correction_machine, options, sensor)
        for (mass, seed, truth), raw, est in zip(keys, raws, ests):
            weight = truth["unbalance_kg_m"] * g
            rows.append({"model": label or name, "plateau_rpm": p, "mass_kg": mass, "seed": seed,
                         "raw_err": raw.unbalance_kg_m / truth["unbalance_kg_m"] - 1,
                         "torque_err": math.hypot(raw.ripple.coef[2], raw.ripple.coef[3]) / weight - 1,
                         "speed_ripple_rpm": raw.ripple.speed_ripple_rpm,
                         "err": est.unbalance_kg_m / truth["unbalance_kg_m"] - 1,
                         "sigma_rel": est.unbalance_kg_m_sigma / truth["unbalance_kg_m"],
                         "gain": est.gain,
                         "j_err": (est.inertia_kg_m2 / truth["inertia_kg_m2"] - 1) if est.inertia_kg_m2 else math.nan,
                         "j_sigma_rel": (est.inertia_kg_m2_sigma / truth["inertia_kg_m2"]) if est.inertia_kg_m2 else math.nan,
                         "angle_err_deg": math.degrees(math.remainder(est.angle_rad - truth["unbalance_angle_rad"],
                                                                      2 * math.pi))})
    return rows


def cells(rows: list[dict]) -> dict[tuple, dict]:
    """Per (model, plateau, mass): the mean raw bias, the RMS corrected error over the seeds (bias
    included), its mean, the mean stated sigma, the inertia's RMS error."""
    out: dict[tuple, dict] = {}
    for r in rows:
        out.setdefault((r["model"], r["plateau_rpm"], r["mass_kg"]), []).append(r)
    agg = {}
    for k, rs in out.items():
        err = np.array([r["err"] for r in rs])
        agg[k] = {"bias": float(np.mean([r["gain"] for r in rs])) - 1,
                  "raw_bias": float(np.mean([r["raw_err"] for r in rs])), "rms": float(np.sqrt(np.mean(err ** 2))),
                  "mean": float(err.mean()), "sd": float(err.std(ddof=1)) if err.size > 1 else math.nan,
                  "sigma": float(np.mean([r["sigma_rel"] for r in rs])),
                  "j_rms": float(np.sqrt(np.nanmean([r["j_err"] ** 2 for r in rs]))),
                  "j_sigma": float(np.nanmean([r["j_sigma_rel"] for r in rs])),
                  "angle_rms_deg": float(np.sqrt(np.mean([r["angle_err_deg"] ** 2 for r in rs])))}
    return agg


def estimate_summary(agg: dict, models) -> str:
    """One row per model: the suspension's bias (its range over the unbalances, at the plateau speeds
    every model ran), the worst corrected RMS error for 0.2-2 kg (every plateau) and at 0.1 kg, and
    the worst inertia error."""
    names = [n for n in models if any(k[0] == n for k in agg)]
    plateaus = sorted(set.intersection(*({k[1] for k in agg if k[0] == n} for n in names))) if names else []
    out = ["| model | " + " | ".join(f"bias at {p} rpm, %" for p in plateaus) + " | worst RMS error 0.2-2 kg, "
           "% | at 0.1 kg, % | worst inertia RMS error, % |", "|---|" + "---|" * (len(plateaus) + 3)]
    for name in names:
        keys = [k for k in agg if k[0] == name]
        cols = []
        for p in plateaus:
            b = [100 * agg[k]["bias"] for k in keys if k[1] == p]
            cols.append(f"{min(b):+.1f} to {max(b):+.1f}")
        big = [100 * agg[k]["rms"] for k in keys if 0.2 <= k[2] <= 2.0]
        small = [100 * agg[k]["rms"] for k in keys if k[2] < 0.2]
        j = [100 * agg[k]["j_rms"] for k in keys]
        out.append(f"| {name} | " + " | ".join(cols) + f" | {max(big):.2f} | {max(small) if small else math.nan:.2f} | "
                   f"{max(j):.2f} |")
    return "\n".join(out)


def estimate_tables(agg: dict, models) -> str:
    out = [estimate_summary(agg, models)]
    for name in models:
        keys = sorted(k for k in agg if k[0] == name)
        if not keys:
            continue
        plateaus = sorted({k[1] for k in keys})
        masses = sorted({k[2] for k in keys})
        for title, field, scale in (("the suspension's bias: what the fit reads on the twin over the truth, less 1, %",
                                     "bias", 100),
                                    ("corrected error, RMS over the noise seeds (bias included), %", "rms", 100),
                                    ("stated sigma, %", "sigma", 100), ("inertia error, RMS, %", "j_rms", 100)):
            out += ["", f"{name}: {title}", "",
                    "| m_u kg | " + " | ".join(f"{p} rpm" for p in plateaus) + " |",
                    "|---|" + "---|" * len(plateaus)]
            for m in masses:
                out.append(f"| {m:g} | " + " | ".join(f"{scale * agg[(name, p, m)][field]:+.2f}" if field == "bias"
                                                    else f"{scale * agg[(name, p, m)][field]:.2f}" for p in plateaus) + " |")
        target = [v["rms"] for k, v in agg.items() if k[0] == name and 0.2 <= k[2] <= 2.0]
        out.append(f"\n{name}: worst RMS error for 0.2 to 2 kg: {100 * max(target):.2f} % (target 5 %)")
    return "\n".join(out)


def drive_table(rows: list[dict]) -> str:
    """Per label and unbalance, over its plateaus and seeds: the torque's own once-per-turn ripple over
    the weight, less 1 (the drum's J w' left in), the load's (the fit's raw value: J w' out, the
    suspension's bias left), the corrected estimate's RMS error, the speed's once-per-turn ripple."""
    out = ["| drive | m_u kg | torque's ripple over m g r, less 1, % | the load's (J w' out), % | "
           "corrected, RMS, % | speed ripple, rpm |", "|---|---|---|---|---|---|"]
    groups: dict[tuple, list[dict]] = {}
    for r in rows:
        groups.setdefault((r["model"], r["mass_kg"]), []).append(r)
    for (label, mass), rs in groups.items():
        te, re_, err, sr = (np.array([r[k] for r in rs]) for k in ("torque_err", "raw_err", "err", "speed_ripple_rpm"))
        out.append(f"| {label} | {mass:g} | {100 * te.min():+.1f} to {100 * te.max():+.1f} | {100 * re_.min():+.1f} to "
                   f"{100 * re_.max():+.1f} | {100 * math.sqrt(float(np.mean(err ** 2))):.2f} | "
                   f"{sr.min():.2f} to {sr.max():.2f} |")
    return "\n".join(out)


# -- part 2: the policies -------------------------------------------------------------------------------
def policies(name: str, loads: int, quick: bool, safe_angles: int = 4) -> dict:
    twin = load_model(name)
    machine = default_machine(twin)
    three_d = "3d" in name
    laundry = Laundry(0.1, 2.0, 0.15 if three_d else 0.0)
    options = FLOOR3D_OPTIONS if three_d else SimOptions()
    plant = Plant(twin, machine=machine, options=options,
                  **(dict(table_masses_kg=(0.2, 1.0, 2.0)) if quick else {}))
    t0 = time.time()
    masses = (0.5, 1.0, 1.5, 2.0) if quick else tuple(round(0.1 * i, 10) for i in range(1, 21))
    rpms = (400.0, 1200.0) if quick else tuple(float(r) for r in range(400, 1401, 100))
    # on the machine on its feet the unbalance's starting angle moves the tub's ends and the feet near the
    # safe map's edges (loads the map at one angle called safe reached the clearance): four angles there
    angles = (tuple(machine.unbalance_angle_rad + 2 * math.pi * k / safe_angles for k in range(safe_angles))
              if three_d and not quick else None)
    safe = plant.safe_map(masses, rpms, (-laundry.offset_m, 0.0, laundry.offset_m) if three_d else (0.0,), angles)
    t_safe = time.time() - t0
    t0 = time.time()
    plant.bias_table()
    t_table = time.time() - t0
    t0 = time.time()
    one = run_cycle(plant, Policy(), Load(1.3, 0.5, 0.0), laundry, seed=99)
    t_one = time.time() - t0
    population = laundry.population(loads, POLICY_SEED)
    out = {"model": name, "machine": machine.as_dict(), "laundry": dataclasses.asdict(laundry), "loads": loads,
           "safe_map": safe.source, "max_safe_rpm": [max([r for r, s in zip(safe.rpms, row) if s], default=0)
                                                     for row in safe.safe],
           "masses_kg": list(safe.masses_kg), "timing_s": {"safe_map": t_safe, "bias_table": t_table, "one_cycle": t_one},
           "one_cycle": one.as_dict(), "load_average": load_average(), "policies": {}}
    for kind in ("fixed", "oracle", "estimate"):
        t0 = time.time()
        pop = run_cycles(plant, Policy(kind=kind), population, laundry, POLICY_SEED)
        out["policies"][kind] = {"summary": pop.summary(), "seconds": time.time() - t0,
                                 "tops": [c.top_rpm for c in pop.cycles]}
        if kind == "estimate":
            errs = [m.estimate.unbalance_kg / m.load.mass_kg - 1 for c in pop.cycles for m in c.measured if m.estimate]
            sig = [m.estimate.unbalance_kg_sigma / m.load.mass_kg for c in pop.cycles for m in c.measured if m.estimate]
            out["estimate_errors"] = {"measurements": len(errs), "rms": float(np.sqrt(np.mean(np.square(errs)))),
                                      "max_abs": float(np.max(np.abs(errs))), "mean_sigma": float(np.mean(sig)),
                                      "refused": sum(1 for c in pop.cycles for m in c.measured if not m.estimate)}
    out["margins"] = {}
    for margin in ((0.0, 0.1) if quick else MARGINS):
        pol = Policy.from_design(Policy().as_design().replace(margin=margin))
        pop = run_cycles(plant, pol, population, laundry, POLICY_SEED)
        out["margins"][margin] = pop.summary()
    return out


def policy_table(results: list[dict]) -> str:
    out = ["| machine | policy | walked | lifted a foot | struck the cabinet | not spun | mean top speed (rpm) | "
           "redistributions | time redistributing per load (s) | wall time (s) |", "|---" * 10 + "|"]
    for r in results:
        for kind, p in r["policies"].items():
            s = p["summary"]
            out.append(f"| {r['model']} | {kind} | {s['walked']} | {s['lifted']} | {s['struck']} | {s['no_spin']} | "
                       f"{s['mean_top_rpm']:.0f} | {s['redistributions']} | {s['mean_time_redistributing_s']:.1f} | "
                       f"{p['seconds']:.0f} |")
    for r in results:
        o, e = r["policies"]["oracle"]["summary"], r["policies"]["estimate"]["summary"]
        t = r["timing_s"]
        out.append(f"\n{r['model']}: the estimate's mean top speed {100 * (e['mean_top_rpm'] / o['mean_top_rpm'] - 1):+.1f} % "
                   f"of the oracle's; its {r['estimate_errors']['measurements']} estimates within "
                   f"{100 * r['estimate_errors']['rms']:.2f} % RMS (worst {100 * r['estimate_errors']['max_abs']:.2f} %, "
                   f"stated sigma {100 * r['estimate_errors']['mean_sigma']:.2f} % on average, "
                   f"{r['estimate_errors']['refused']} refused); safe map {t['safe_map']:.0f} s, bias table "
                   f"{t['bias_table']:.1f} s, one cycle {t['one_cycle']:.2f} s (load average {r['load_average']})")
        out.append("\n| margin | walked | lifted | struck | mean top speed (rpm) | redistributions |\n|---|---|---|---|---|---|")
        for margin, s in r["margins"].items():
            out.append(f"| {float(margin):g} | {s['walked']} | {s['lifted']} | {s['struck']} | {s['mean_top_rpm']:.0f} | "
                       f"{s['redistributions']} |")
    return "\n".join(out)


# -- figures ------------------------------------------------------------------------------------------------
def figures(agg: dict, results: list[dict], folder: Path, dpi: int = 110) -> None:
    import io

    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    folder.mkdir(parents=True, exist_ok=True)

    def save(fig, name):
        buf = io.BytesIO()
        fig.savefig(buf, format="png", dpi=dpi)
        plt.close(fig)
        atomic_write_bytes(folder / name, buf.getvalue())
        print(f"wrote {folder / name}")

    keys = [k for k in agg if k[0] == "washer2d"]
    if keys:
        plateaus = sorted({k[1] for k in keys})
        masses = sorted({k[2] for k in keys})
        fig, (a, b) = plt.subplots(1, 2, figsize=(11, 4.2), constrained_layout=True)
        for p, c in zip(plateaus, plt.cm.viridis(np.linspace(0, 0.9, len(plateaus)))):
            a.plot(masses, [100 * agg[("washer2d", p, m)]["bias"] for m in masses], "--", color=c)
            a.plot(masses, [100 * agg[("washer2d", p, m)]["mean"] for m in masses], "-o", color=c, ms=3, label=f"{p} rpm")
            b.plot(masses, [100 * agg[("washer2d", p, m)]["rms"] for m in masses], "-o", color=c, ms=3, label=f"{p} rpm")
            b.plot(masses, [100 * agg[("washer2d", p, m)]["sigma"] for m in masses], ":", color=c)
        a.axhline(0, color="k", lw=0.5)
        a.set(xlabel="unbalance (kg at 0.25 m)", ylabel="error (%)",
              title="washer2d (rig): the suspension's bias dashed, corrected error solid")
        b.axhline(5, color="r", lw=0.8)
        b.set(xlabel="unbalance (kg at 0.25 m)", ylabel="RMS error over noise seeds (%)", yscale="log",
              title="corrected error RMS solid, stated sigma dotted; target 5 % red")
        a.legend(fontsize=7, ncol=2)
        save(fig, "unbalance_estimate.png")
    models = sorted({k[0] for k in agg})
    if models:
        cols = min(3, len(models))
        rows_ = -(-len(models) // cols)
        fig, axes = plt.subplots(rows_, cols, figsize=(4.2 * cols, 3.3 * rows_), squeeze=False, constrained_layout=True)
        for ax in axes.ravel()[len(models):]:
            ax.set_visible(False)
        for ax, name in zip(axes.ravel(), models):
            ks = [k for k in agg if k[0] == name]
            plateaus = sorted({k[1] for k in ks})
            for m in sorted({k[2] for k in ks}):
                ax.plot(plateaus, [100 * agg[(name, p, m)]["bias"] for p in plateaus], "-o", ms=3,
                        color=plt.cm.plasma(0.85 * m / 2.0), label=f"{m:g} kg")
            ax.axhline(0, color="k", lw=0.5)
            ax.set(title=name, xlabel="plateau (rpm)", ylabel="the suspension's bias (%)")
            ax.legend(fontsize=6, ncol=2)
        save(fig, "unbalance_bias.png")
    if results:
        fig, axes = plt.subplots(1, len(results), figsize=(5.5 * len(results), 3.8), squeeze=False,
                                 constrained_layout=True)
        for ax, r in zip(axes[0], results):
            kinds = list(r["policies"])
            x = np.arange(len(kinds))
            for j, (field, label) in enumerate((("walked", "walked"), ("lifted", "lifted a foot"),
                                                ("struck", "struck the cabinet"), ("no_spin", "not spun"))):
                ax.bar(x + 0.2 * (j - 1.5), [r["policies"][k]["summary"][field] for k in kinds], 0.2, label=label)
            ax.set_xticks(x, [f"{k}\n{r['policies'][k]['summary']['mean_top_rpm']:.0f} rpm mean" for k in kinds])
            ax.set(ylabel=f"spins of {r['loads']} loads", title=r["model"])
            ax.legend(fontsize=7)
        save(fig, "unbalance_policies.png")


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--quick", action="store_true", help="a small subset (for the tests)")
    ap.add_argument("--part", choices=("estimate", "policies", "drive", "all"), default="all")
    ap.add_argument("--figures", type=Path, default=None, help="folder for the PNG figures")
    ap.add_argument("--json", type=Path, default=None, help="write every number as JSON")
    ap.add_argument("--safe-angles", type=int, default=4,
                    help="washer3d_floor's safe map at this many starting angles of the unbalance (default 4)")
    ap.add_argument("--from", dest="source", type=Path, default=None,
                    help="print the tables and draw the figures of a JSON this script wrote, without running")
    args = ap.parse_args(argv)
    if args.source:
        data = json.loads(args.source.read_text())
        agg = cells(data["estimate"])
        print(estimate_tables(agg, dict.fromkeys(r["model"] for r in data["estimate"])))
        print(policy_table(data["policies"]))
        if data.get("drive"):
            drive_rows = data["drive"]
            print(estimate_tables(cells(drive_rows), dict.fromkeys(r["model"] for r in drive_rows)))
            print("\n" + drive_table(drive_rows))
        if args.figures:
            figures(agg, data["policies"], args.figures)
        return 0
    rows, results, drive_rows = [], [], []
    if args.part in ("estimate", "all"):
        for name, grid in (QUICK_MODELS if args.quick else ESTIMATE_MODELS).items():
            t0 = time.time()
            rows += estimate_grid(name, grid)
            print(f"# estimate on {name}: {time.time() - t0:.0f} s (load average {load_average()})", flush=True)
        agg = cells(rows)
        print(estimate_tables(agg, (QUICK_MODELS if args.quick else ESTIMATE_MODELS)), flush=True)
    else:
        agg = {}
    if args.part in ("policies", "all"):
        for name in (("washer2d",) if args.quick else ("washer2d", "washer3d_floor")):
            t0 = time.time()
            results.append(policies(name, 4 if args.quick else LOADS, args.quick, args.safe_angles))
            print(f"# policies on {name}: {time.time() - t0:.0f} s (load average {load_average()})", flush=True)
        print(policy_table(results), flush=True)
    if args.part in ("drive", "all"):
        runs = QUICK_DRIVE_RUNS if args.quick else DRIVE_RUNS
        for label, grid, drive, corrected_on in runs:
            t0 = time.time()
            drive_rows += estimate_grid("washer2d", grid, drive, corrected_on, label)
            print(f"# estimate, {label}: {time.time() - t0:.0f} s (load average {load_average()})", flush=True)
        labels = dict.fromkeys(label for label, *_ in runs)
        print(estimate_tables(cells(drive_rows), labels), flush=True)
        print("\n" + drive_table(drive_rows), flush=True)
    if args.figures and args.part != "drive":
        figures(agg, results, args.figures, dpi=30 if args.quick else 110)  # quick: the same figures, coarse
    if args.json:
        atomic_write_text(args.json, json.dumps({"estimate": rows, "cells": {"|".join(map(str, k)): v for k, v in agg.items()},
                                                 "policies": results, "drive": drive_rows}, indent=1, default=float))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
