"""Robust design for real laundry: single-case against robust optima, the profile lever, safe-speed envelopes.

    python scripts/robust_study.py [--out recordings/robust] [--population 50] [--generations 100]
                                   [--profile-population 20] [--profile-generations 20] [--fresh]
    python scripts/robust_study.py --quick --out DIR   # every step at a tiny budget (the tests)

Every number of the study in docs/robust.md comes from here. The machine is the CLI's default (rig) with a
motor torque limit of TORQUE_NM (an estimate), the load set models/loads.toml. Each step is a
`twin` command (printed before it runs) writing JSON under --out; a step whose JSON exists is
skipped (the GA runs checkpoint, so an interrupted study resumes where it stopped; --fresh starts
again). Then it writes OUT/robust_study.{md,json} and docs/robust_envelopes.png. --quick: every GA
4 x 1 over two of the load cases, envelopes of 2 x 2 cells (no PNG each), 1 design for the step check,
the figure into OUT (seconds, for the tests).

  1. the twin's single-case f3 optimum (900 rpm, the rig's own unbalance) and the robust optimum
     (worst f3 over models/loads.toml), same GA settings and seed;
  2. the paper's original and Table-5 f3 designs and both optima, case by case over the load set;
  3. the profile lever alone: ramp time constant and plateau searched for a fixed suspension
     (the original and the robust one), transient window over the whole spin-up (0:10 s);
  4. the envelopes (unbalance x top speed) of the original and the robust design;
  5. what the step check costs outside the validated step envelope at the models' 5 ms (1200 rpm;
     the light load), against 900 rpm inside it.
"""

from __future__ import annotations

import argparse
import json
import shlex
import sys
import time
import types
from pathlib import Path

import numpy as np

from twin.cli import main as twin_main
from twin.core.design import PRESETS
from twin.core.metrics import feasible
from twin.core.output import atomic_write_text, write_json

TORQUE_NM = 30.0  # estimate of a washer drive's torque at the drum (the paper's ramp needs 18-25 N m here)
LOADS = "loads"
QUICK_LOADS = """# two cases of models/loads.toml, for scripts/robust_study.py --quick
[[case]]
name = "light-900"
unbalance_mass_kg = 0.3
rpm = 900

[[case]]
name = "heavy-1200"
unbalance_mass_kg = 1.0
rpm = 1200
"""
GA = ["--fitness", "f3", "--seed", "0"]  # twin optimize's defaults (scripts/optimizer_benchmark.py)
# 3.5 ms keeps every load case (up to 1360 rpm) inside the validated step envelope (docs/accuracy.md):
# at the models' 5 ms, 1200 rpm runs would each be repeated at half the step.
MACHINE = ["--set", f"motor_torque_limit_Nm={TORQUE_NM:g}", "--dt", "0.0035"]
PROFILE_GENES = "tau_s=0.8:3,plateau_rpm=100:600,plateau_s=0:6"
WHOLE_SPIN_UP = ["--transient", "0:10"]
ROOT = Path(__file__).resolve().parent.parent


def twin(*argv: str, out: Path | None = None, fresh: bool = False) -> float | None:
    """Run one twin command in-process (printed first); skip it when its output exists (None). Returns seconds."""
    if out is not None and out.exists() and not fresh:
        print(f"# have {out}: skipping  twin {' '.join(shlex.quote(a) for a in argv)}", file=sys.stderr)
        return None
    print(f"$ twin {' '.join(shlex.quote(a) for a in argv)}", file=sys.stderr)
    t0 = time.perf_counter()
    rc = twin_main(list(argv))
    if rc not in (0, 3):
        raise SystemExit(f"twin {argv[0]} failed with status {rc}")
    return time.perf_counter() - t0


def design_args(design: dict) -> list[str]:
    return [a for k, v in design.items() if not k.startswith("profile.") for a in ("--set", f"{k}={v!r}")]


def profile_args(profile: dict) -> list[str]:
    out = ["--tau", repr(profile["tau_s"])]
    if profile.get("plateau_rpm") is not None:
        out += ["--plateau-rpm", repr(profile["plateau_rpm"]), "--plateau-s", repr(profile["plateau_s"])]
    return out


def load(path: Path) -> dict:
    return json.loads(path.read_text())


def cell(case: dict) -> str:
    m = case["metrics"]
    if case["status"] != "ok":
        return case["status"]
    dead = "" if m["stepping_ok"] else " **steps**"
    return f"{m['f3']:.2f} ({m['stepping_margin_N']:+.1f} N){dead}"


def cases_table(columns: list[tuple[str, dict]]) -> str:
    head = "| case | " + " | ".join(n for n, _ in columns) + " |"
    lines = [head, "|" + "---|" * (len(columns) + 1)]
    for i, c in enumerate(columns[0][1]["cases"]):
        lines.append(f"| {c['name']} | " + " | ".join(cell(r["cases"][i]) for _, r in columns) + " |")
    for label, key in (("worst f3 (aggregate)", "worst"), ("mean f3", "mean")):
        row = []
        for _, r in columns:
            f3 = [c["metrics"]["f3"] for c in r["cases"]]
            dead = [c["name"] for c in r["cases"] if not feasible(c["status"], c["metrics"]["stepping_ok"])]
            value = min(f3) if key == "worst" else float(np.mean(f3))
            row.append(f"0 (dead: steps in {len(dead)})" if dead else f"**{value:.2f}**")
        lines.append(f"| {label} | " + " | ".join(row) + " |")
    worst = [min(c["metrics"]["stepping_margin_N"] for c in r["cases"]) for _, r in columns]
    lines.append("| worst stepping margin | " + " | ".join(f"{w:+.1f} N" for w in worst) + " |")
    return "\n".join(lines)


def designs_table(rows: list[tuple[str, dict, str]]) -> str:
    names = [k for k in rows[0][1] if not k.startswith("profile.")]
    lines = ["| design | " + " | ".join(names) + " | from |", "|" + "---|" * (len(names) + 2)]
    for label, d, src in rows:
        lines.append(f"| {label} | " + " | ".join(f"{d[k]:.5g}" for k in names) + f" | {src} |")
    return "\n".join(lines)


def envelope_grid(path: Path):
    """An envelope JSON as the attributes twin.studies.envelope.heatmap reads."""
    r = load(path)
    shape = (len(r["unbalance_kg"]), len(r["rpm"]))
    grid = r["grid"]
    margin = np.array([np.nan if g["stepping_margin_N"] is None else g["stepping_margin_N"] for g in grid])
    return types.SimpleNamespace(masses_kg=tuple(r["unbalance_kg"]), rpms=tuple(r["rpm"]),
                                 margin_N=margin.reshape(shape), safe=np.array([g["safe"] for g in grid]).reshape(shape),
                                 max_safe_rpm=r["max_safe_rpm"], clearance_mm=r["clearance_mm"])


def step_check_cost(n: int = 12) -> dict:
    """Seconds for n designs at the models' own 5 ms: at 900 rpm (inside the validated step
    envelope), at 1200 rpm and with the light case's 0.3 kg at 900 rpm (outside: the spin number,
    and the servo number of a drum with less inertia; every ok run is repeated at half the step),
    with the statuses, checked (auto) and not (never)."""
    from twin import SpinProfile, load_model
    from twin.cli.common import default_machine
    from twin.evaluation.local import evaluate
    from twin.sim.simulation import SimOptions
    from twin.core.space import paper

    model = load_model()
    machine = default_machine(model, None).replace(motor_torque_limit_Nm=TORQUE_NM)
    designs = paper().designs(paper().lhs(n, seed=0))
    from twin.sim.simulation import step_numbers

    out = {}
    for label, rpm, mu in (("900 rpm", 900, None), ("1200 rpm", 1200, None), ("0.3 kg, 900 rpm", 900, 0.3)):
        m = machine if mu is None else machine.replace(unbalance_mass_kg=mu)
        numbers = step_numbers(model.compile(designs[0], m), SpinProfile(rpm=rpm), model)
        for check in ("auto", "never"):
            t0 = time.perf_counter()
            got = evaluate(model, designs, m, SpinProfile(rpm=rpm), options=SimOptions(check_step=check))
            out[f"{label}|{check}"] = {"seconds": time.perf_counter() - t0, "spin_number": numbers["spin"],
                                       "servo_number": numbers["servo"], "statuses": sorted({x.status for x in got})}
    return out


def main(argv=None) -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--out", default="recordings/robust")
    ap.add_argument("--population", type=int, default=50)
    ap.add_argument("--generations", type=int, default=100)
    ap.add_argument("--profile-population", type=int, default=20)
    ap.add_argument("--profile-generations", type=int, default=20)
    ap.add_argument("--fresh", action="store_true", help="run every step again")
    ap.add_argument("--quick", action="store_true", help="every step at a tiny budget, the figure into --out (the tests)")
    a = ap.parse_args(argv)
    grid, loads = [], LOADS  # the envelopes' unbalance x speed grid: the command's default
    out = Path(a.out)
    out.mkdir(parents=True, exist_ok=True)
    if a.quick:  # tiny budgets, two of the load set's cases
        a.population, a.generations, a.profile_population, a.profile_generations = 4, 1, 4, 1
        grid = ["--masses", "0.5,1.0", "--rpms", "900,1200"]
        loads = str(out / "quick_loads.toml")
        atomic_write_text(loads, QUICK_LOADS)
    budget = ["--population", str(a.population), "--generations", str(a.generations)]
    pbudget = ["--population", str(a.profile_population), "--generations", str(a.profile_generations)]
    timing = out / "seconds.json"  # wall time of each GA run, kept when a rerun skips it
    seconds = load(timing) if timing.exists() and not a.fresh else {}

    def timed(key: str, took: float | None) -> None:
        if took is not None:
            seconds[key] = took
            write_json(timing, seconds)

    # 1. the two optima
    for name, extra in (("single", []), ("robust", ["--loads", loads, "--aggregate", "worst"])):
        timed(f"ga_{name}", twin("optimize", *GA, *budget, *MACHINE, *extra, "--quiet", "--json",
                                     str(out / f"ga_{name}.json"), "--checkpoint", str(out / f"ga_{name}.ckpt"),
                                     out=out / f"ga_{name}.json", fresh=a.fresh))
    single, robust = (load(out / f"ga_{n}.json") for n in ("single", "robust"))
    designs = {"original": PRESETS["paper"].as_dict(), "paper-f3": PRESETS["paper-f3"].as_dict(),
               "single": single["best"]["design"], "robust": robust["best"]["design"]}

    # 2. every design case by case
    for name, d in designs.items():
        twin("simulate", *design_args(d), *MACHINE, "--loads", loads, "--json", str(out / f"cases_{name}.json"),
             out=out / f"cases_{name}.json", fresh=a.fresh)
    cases = {n: load(out / f"cases_{n}.json") for n in designs}

    # 3. the profile lever alone, on the original and on the robust suspension
    for name in ("original", "robust"):
        twin("simulate", *design_args(designs[name]), *MACHINE, "--loads", loads, *WHOLE_SPIN_UP, "--json",
             str(out / f"ramp_{name}.json"), out=out / f"ramp_{name}.json", fresh=a.fresh)
        timed(f"profile_{name}", twin(
            "optimize", *GA, *pbudget, *MACHINE, "--space", "fixed", *design_args(designs[name]), "--profile-genes",
            PROFILE_GENES, "--loads", loads, *WHOLE_SPIN_UP, "--quiet", "--json", str(out / f"profile_{name}.json"),
            "--checkpoint", str(out / f"profile_{name}.ckpt"), out=out / f"profile_{name}.json", fresh=a.fresh))
        best = load(out / f"profile_{name}.json")
        twin("simulate", *design_args(designs[name]), *profile_args(best["best_profile"]), *MACHINE, "--loads", loads,
             *WHOLE_SPIN_UP, "--json", str(out / f"tuned_{name}.json"), out=out / f"tuned_{name}.json", fresh=a.fresh)

    # 4. the envelopes of the original and the robust design
    for name in ("original", "robust"):
        twin("envelope", *design_args(designs[name]), *MACHINE, *grid, "--quiet", "--json", str(out / f"envelope_{name}.json"),
             *([] if a.quick else ["--png", str(out / f"envelope_{name}.png")]),
             "--record", str(out / f"envelope_{name}.rrd"),
             out=out / f"envelope_{name}.json", fresh=a.fresh)
    from twin.studies.envelope import heatmap

    envs = {n: envelope_grid(out / f"envelope_{n}.json") for n in ("original", "robust")}
    figure = (out if a.quick else ROOT / "docs") / "robust_envelopes.png"
    heatmap([("the paper's original design", envs["original"]), ("the robust optimum (worst f3 over loads.toml)",
                                                                  envs["robust"])], figure,
            title=f"Safe spin-speed envelopes on the rig machine ({TORQUE_NM:g} N m drive, clearance "
                  f"{envs['original'].clearance_mm:g} mm); crosses: unsafe")

    # 5. the step check above the validated envelope
    cost = step_check_cost(1 if a.quick else 12)

    # the report
    md = ["# Robust design study (scripts/robust_study.py)", "",
          f"Machine: rig with a {TORQUE_NM:g} N m motor torque limit; load set models/loads.toml; GA "
          f"{a.population} x {a.generations} (profile lever {a.profile_population} x {a.profile_generations}), "
          "seed 0.", "",
          designs_table([("original (docs/paper.md)", designs["original"], "paper"),
                         ("paper f3 (Table 5)", designs["paper-f3"], "paper"),
                         ("twin single-case f3 optimum", designs["single"],
                          f"GA, {single['evaluations']} designs, {seconds.get('ga_single', 0):.0f} s"),
                         ("twin robust optimum", designs["robust"],
                          f"GA worst over {len(cases['original']['cases'])} cases, {robust['evaluations']} designs, "
                          f"{seconds.get('ga_robust', 0):.0f} s")]), "",
          "Case by case (f3 in 1/m, stepping margin in N; windows 0:5 and 10:12 s):", "",
          cases_table([("original", cases["original"]), ("paper f3", cases["paper-f3"]),
                       ("single-case optimum", cases["single"]), ("robust optimum", cases["robust"])]), "",
          "The profile lever alone (suspension fixed; transient window 0:10 s, the whole spin-up):", "",
          "| suspension | drive | tau (s) | plateau | worst f3 | mean f3 | worst margin (N) | slowest spin-up (s) |",
          "|---|---|---|---|---|---|---|---|"]
    for name in ("original", "robust"):
        for label, key in (("paper ramp", "ramp"), ("tuned profile", "tuned")):
            r = load(out / f"{key}_{name}.json")
            p = r["profile"]
            plateau = (f"{p['plateau_rpm']:.0f} rpm for {p['plateau_s']:.2f} s" if p.get("plateau_rpm") is not None
                       else "none")
            f3 = [c["metrics"]["f3"] for c in r["cases"]]
            md.append(f"| {name} | {label} | {p['tau_s']:.3f} | {plateau} | {r['fitness']['f3']:.2f} | "
                      f"{np.mean(f3):.2f} | {r['metrics']['stepping_margin_N']:+.1f} | "
                      f"{r['metrics']['spin_up_s']:.2f} |")
    md += ["", "Highest safe speed per unbalance (rpm; '-': none):", "",
           "| unbalance (kg) | " + " | ".join(f"{m:g}" for m in envs["original"].masses_kg) + " |",
           "|---|" + "---|" * len(envs["original"].masses_kg)]
    for name in ("original", "robust"):
        md.append(f"| {name} | " + " | ".join("-" if t is None else f"{t:.0f}" for t in envs[name].max_safe_rpm)
                  + " |")
    from twin.sim.simulation import ENVELOPE

    env = ENVELOPE["rk4"]
    md += ["", f"Step check outside the validated envelope ({1 if a.quick else 12} designs, 12 s at RK4 5 ms; envelope: spin <= "
           f"{env['spin']:g}, servo <= {env['servo']:g}, suspension <= {env['suspension']:g}):", "",
           "| run | spin number | servo number | check | seconds | statuses |", "|---|---|---|---|---|---|"]
    for key, v in cost.items():
        label, check = key.split("|")
        md.append(f"| {label} | {v['spin_number']:.3f} | {v['servo_number']:.3f} | {check} | {v['seconds']:.2f} | "
                  f"{', '.join(v['statuses'])} |")
    text = "\n".join(md) + "\n"
    atomic_write_text(out / "robust_study.md", text)
    write_json(out / "robust_study.json", {"designs": designs, "cases": cases, "seconds": seconds,
                                           "step_check": cost, "torque_limit_Nm": TORQUE_NM})
    print(text)
    print(f"figure: {figure}", file=sys.stderr)


if __name__ == "__main__":
    main()
