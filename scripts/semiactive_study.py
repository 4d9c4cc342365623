"""Semi-active dampers on the paper's machine: what a controlled damper buys over the best passive one.

    python scripts/semiactive_study.py [--quick] [--out recordings/semiactive] [--png-dir docs]
    python scripts/semiactive_study.py --throughput | --convergence [--quick]

Every number in docs/semiactive.md comes from here (it prints the tables and writes
OUT/semiactive_study.json and five PNGs). The machine is the CLI's default (the rig's, models/rig.json),
the profile the paper's 900 rpm ramp (12 s), the windows the default ones, RK4 at 5 ms.

  a. the paper's f3 design with and without the shipped schedule (c_high 1200 N s/m, 40-250 rpm,
     tau_s 15 ms): transient peaks, steady amplitude, the cabinet force at full spin, stepping margin;
  b. the best semi-active design (the six and c_hi, on, off as genes) against the best passive one
     (the six), the same GA budget and seed, on f3 and on the worst case of models/loads.toml;
  c. the amplitude feedback law against the schedule, each law's three genes searched for the
     paper's f3 design at one budget, and the feedback runner's designs/s;
  d. the gain of (b)'s design against the response time tau_s (5-50 ms), and of (c)'s feedback
     law against its sensing delay;
  e. the force, coefficient and dissipated power of (b)'s dampers, nominal and in the worst case.

--quick: GA population 4 x 1 generation (instead of 24 x 12), one point per sweep, two of the load
cases, a 3 s spin-up, the figures into OUT rather than docs/; the numbers differ, the code paths are the same (the test suite runs it;
with --throughput or --convergence: 2 designs once, one case at one step).

--throughput: instead, designs/s of the schedule and of the feedback law (the best of three calls
of 32 designs each, taken in turn).

--convergence: instead, the scheduled damper against the independent reference (tests/reference_ode.py)
on the cases tests/test_semiactive.py holds, at 5, 2.5, 2 and 1 ms: the largest relative error over
the Table-2 measures and f3, and the stepping margin's error against M g fc.
"""

from __future__ import annotations

import argparse
import json
import sys
import time
from pathlib import Path

import numpy as np

from twin import SpinProfile, evaluate, load_model, simulate
from twin.core.design import preset
from twin.core.machine import Machine
from twin.core.metrics import compute_metrics, stepping_margin
from twin.core.output import write_json
from twin.core.space import DesignSpace
from twin.core.metrics import Windows
from twin.evaluation.designs import DesignEvaluator
from twin.evaluation.loads import LoadSet, evaluate_loads, load
from twin.sim.simulation import SimOptions
from twin.model.twin_model import TwinModel, models_dir
from twin.studies.optimize import GASettings, optimize

SIX = ("k", "c", "xs", "zs", "xd", "zd")
LAW = ("c_hi", "on", "off")
# The budget of each run; the spin profile and windows (duration_s, tau_s, transient, steady): the
# paper's 12 s ramp and the default windows, or for --quick a short ramp that costs a quarter.
FULL = {"population": 24, "generations": 12, "robust_population": 16, "robust_generations": 8,
        "taus_s": (0.005, 0.01, 0.015, 0.02, 0.03, 0.05), "delays_s": (0.005, 0.01, 0.02, 0.03, 0.05),
        "duration_s": 12.0, "tau_s": 1.8, "transient": (0.0, 5.0), "steady": (10.0, 12.0), "timed_designs": 32}
QUICK = {"population": 4, "generations": 1, "robust_population": 4, "robust_generations": 1, "taus_s": (0.015,),
         "delays_s": (0.01,), "duration_s": 3.0, "tau_s": 0.3, "transient": (0.0, 1.5), "steady": (2.0, 3.0),
         "cases": ("light-900", "heavy-1200"), "timed_designs": 2}
SEED = 0
TABLE = ("x_tr_max_mm", "x_tr_min_mm", "z_tr_max_mm", "z_tr_min_mm", "x_ss_amp_mm", "z_ss_amp_mm",
         "span_tr_m", "span_st_m", "f3", "stepping_margin_N")


def rig(twin: TwinModel) -> Machine:
    return Machine.load(models_dir() / "rig.json", base=twin.machine)


def with_numeric(twin: TwinModel, name: str, value: float) -> TwinModel:
    """The model with one twin:control numeric changed (tau_s, delay_s: not design variables)."""
    key = f'<numeric name="twin:control:{name}" data="'
    head, rest = twin.xml.split(key, 1)
    return TwinModel(head + key + repr(float(value)) + rest[rest.index('"'):], f"{twin.where} ({name}={value:g})")


def load_set(budget: dict) -> LoadSet:
    """models/loads.toml, or the budget's cases of it."""
    cases = load("loads")
    if "cases" not in budget:
        return cases
    return LoadSet(tuple(c for c in cases.cases if c.name in budget["cases"]), cases.source)


def run_of(budget: dict) -> tuple[SpinProfile, Windows]:
    """The spin profile and windows every run of the study uses."""
    return (SpinProfile(duration_s=budget["duration_s"], tau_s=budget["tau_s"]),
            Windows(transient=tuple(budget["transient"]), steady=tuple(budget["steady"])))


def full_spin_force(traj, windows: Windows) -> dict:
    """The cabinet force over the steady window (10-12 s): its largest horizontal, vertical and total."""
    st = traj.t >= windows.steady[0]
    f = traj.force[st]
    return {"f_hor_max_N": float(np.abs(f[:, 0]).max()), "f_ver_max_N": float(np.abs(f[:, 1]).max()),
            "f_max_N": float(np.hypot(f[:, 0], f[:, 1]).max())}


def row(metrics, traj=None, windows: Windows | None = None) -> dict:
    out = {k: float(getattr(metrics, k)) for k in TABLE}
    if traj is not None:
        out |= full_spin_force(traj, windows)
    return out


def ga(twin: TwinModel, genes: tuple[str, ...], base, machine: Machine, budget: dict, robust: bool = False) -> tuple:
    """A GA on f3 over the named genes (the others at base), on the nominal case or (robust) the
    worst case of models/loads.toml; (best design, its nominal metrics, evaluations, seconds)."""
    space = twin.space()
    space = DesignSpace(tuple(g for g in space.genes if g.name in genes), base, "study")
    pop, gens = ((budget["robust_population"], budget["robust_generations"]) if robust
                 else (budget["population"], budget["generations"]))
    settings = GASettings(fitness="f3", population=pop, generations=gens, seed=SEED)
    profile, windows = run_of(budget)
    evaluator = None
    if robust:
        evaluator = DesignEvaluator(twin, machine, profile, windows, SimOptions(), None, load_set(budget), "worst")
    t0 = time.perf_counter()
    result = optimize(twin, space, settings, machine=machine, profile=profile, windows=windows, evaluator=evaluator)
    seconds = time.perf_counter() - t0
    best = evaluate(twin, [result.best_design], machine, profile, windows)[0]
    return result.best_design, best, result.evaluations, seconds


def loads_row(twin: TwinModel, design, machine: Machine, budget: dict) -> dict:
    """The design over models/loads.toml: the case that limits it (worst_case: the first dead one,
    else the one of lowest f3), and the lowest f3 and stepping margin over the cases, each with the
    case it comes from (a case that gave no number, step_not_converged, counts as the lowest)."""
    profile, windows = run_of(budget)
    lr = evaluate_loads(twin, [design], load_set(budget), machine, profile=profile, windows=windows)[0]
    f3 = [float(m.f3) for m in lr.metrics]
    margin = [float(m.stepping_margin_N) for m in lr.metrics]
    i = next((k for k, v in enumerate(f3) if np.isnan(v)), int(np.nanargmin(f3)))
    j = next((k for k, v in enumerate(margin) if np.isnan(v)), int(np.nanargmin(margin)))
    return {"worst_case": lr.worst_case("f3"), "f3_worst": f3[i], "f3_worst_case": lr.names[i],
            "stepping_margin_worst_N": margin[j], "margin_worst_case": lr.names[j], "dead_cases": list(lr.dead_cases)}


def designs_per_s(twin: TwinModel, design, machine: Machine, n: int | None = None, budget: dict = FULL) -> float:
    profile, windows = run_of(budget)
    n = n or budget["timed_designs"]
    evaluate(twin, [design], machine, profile, windows)  # the base is built once per model and run options
    t0 = time.perf_counter()
    evaluate(twin, [design] * n, machine, profile, windows)
    return n / (time.perf_counter() - t0)


def study(budget: dict) -> dict:
    passive, semi, fb = load_model("washer2d"), load_model("washer2d_semiactive"), load_model("washer2d_feedback")
    machine = rig(semi)
    f3 = preset("paper-f3").as_dict()
    profile, windows = run_of(budget)
    out: dict = {"machine": machine.as_dict(), "budget": {k: v for k, v in budget.items()}, "seed": SEED}
    # (a) the paper's f3 design, passive and scheduled
    d_sched = semi.design.replace(**f3)
    tr_p, tr_s = (simulate(passive, preset("paper-f3"), machine, profile)[0],
                  simulate(semi, d_sched, machine, profile)[0])
    out["a"] = {"law": semi.control_values(d_sched),
                "passive": row(compute_metrics(tr_p, windows), tr_p, windows),
                "scheduled": row(compute_metrics(tr_s, windows), tr_s, windows)}
    # (b) best passive against best semi-active, the same budget
    bp, mp, np_, tp = ga(passive, SIX, passive.design, machine, budget)
    bs, ms, ns, ts = ga(semi, SIX + LAW, semi.design, machine, budget)
    out["b"] = {"passive": {"design": bp.as_dict(), "evaluations": np_, "seconds": tp, **row(mp),
                            **loads_row(passive, bp, machine, budget)},
                "semiactive": {"design": bs.as_dict(), "evaluations": ns, "seconds": ts, **row(ms),
                               **loads_row(semi, bs, machine, budget)}}
    rp, mrp, nrp, trp = ga(passive, SIX, passive.design, machine, budget, robust=True)
    rs, mrs, nrs, trs = ga(semi, SIX + LAW, semi.design, machine, budget, robust=True)
    out["b"]["robust"] = {
        "passive": {"design": rp.as_dict(), "evaluations": nrp, "seconds": trp, **row(mrp), **loads_row(passive, rp, machine, budget)},
        "semiactive": {"design": rs.as_dict(), "evaluations": nrs, "seconds": trs, **row(mrs),
                       **loads_row(semi, rs, machine, budget)}}
    # (c) feedback against schedule: each law's genes for the paper's f3 design
    bsc, msc, nsc, tsc = ga(semi, LAW, semi.design.replace(**f3), machine, budget)
    bfb, mfb, nfb, tfb = ga(fb, LAW, fb.design.replace(**f3), machine, budget)
    out["c"] = {"schedule": {"design": bsc.as_dict(), "evaluations": nsc, "seconds": tsc, **row(msc),
                             **loads_row(semi, bsc, machine, budget), "designs_per_s": designs_per_s(semi, bsc, machine, budget=budget)},
                "feedback": {"design": bfb.as_dict(), "evaluations": nfb, "seconds": tfb, **row(mfb),
                             **loads_row(fb, bfb, machine, budget), "designs_per_s": designs_per_s(fb, bfb, machine, budget=budget)},
                "passive_f3": row(compute_metrics(tr_p, windows))}
    # (d) response time and sensing delay
    ref_f3 = out["b"]["passive"]["f3"]
    taus = []
    for tau in budget["taus_s"]:
        m = evaluate(with_numeric(semi, "tau_s", tau), [bs], machine, profile, windows)[0]
        taus.append({"tau_s": tau, "f3": m.f3, "gain_pct": 100 * (m.f3 / ref_f3 - 1), "status": m.status,
                     "stepping_margin_N": m.stepping_margin_N})
    delays = []
    for delay in budget["delays_s"]:
        m = evaluate(with_numeric(fb, "delay_s", delay), [bfb], machine, profile, windows)[0]
        delays.append({"delay_s": delay, "f3": m.f3, "gain_pct": 100 * (m.f3 / out["a"]["passive"]["f3"] - 1),
                       "status": m.status})
    out["d"] = {"tau": taus, "delay": delays, "reference_f3": ref_f3}
    # (e) sizing: (b)'s dampers, nominal and in the worst case
    cases = load_set(budget)
    worst = next(c for c in cases.cases if c.name == out["b"]["semiactive"]["worst_case"])
    wm, wp = cases.runs(machine, profile)
    k = cases.names.index(worst.name)
    sizing = {}
    trajs = {"nominal": simulate(semi, bs, machine, profile)[0], worst.name: simulate(semi, bs, wm[k], wp[k])[0]}
    for name, tr in trajs.items():
        sizing[name] = {d: _sizing(tr, d) for d in tr.control}
    out["e"] = sizing
    return out, {"a": (tr_p, tr_s), "e": trajs, "c": (simulate(semi, bsc, machine, profile)[0],
                                                               simulate(fb, bfb, machine, profile)[0])}


def _sizing(tr, d: str) -> dict:
    s = tr.control[d]
    on = s["s"] > 0.5
    return {"force_max_N": float(np.abs(s["force_N"]).max()), "c_max_Ns_per_m": float(s["c_Ns_per_m"].max()),
            "velocity_max_m_s": float(np.abs(s["force_N"] / s["c_Ns_per_m"]).max()),
            "power_max_W": float(s["power_W"].max()), "power_mean_W": float(s["power_W"].mean()),
            "power_mean_on_W": float(s["power_W"][on].mean()) if on.any() else 0.0,
            "energy_J": float(s["power_W"].sum() * tr.dt), "on_s": float(on.sum() * tr.dt)}


# -- figures ------------------------------------------------------------------------------------------------
def figures(out: dict, trajs: dict, png_dir: Path, dpi: int = 110) -> list[Path]:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    paths = []
    tr_p, tr_s = trajs["a"]
    fig, ax = plt.subplots(4, 1, figsize=(8, 9))
    for tr, label, style in ((tr_p, "passive", "-"), (tr_s, "scheduled", "-")):
        ax[0].plot(tr.t, 1e3 * tr.x, style, lw=0.8, label=label)
        ax[1].plot(tr.t, 1e3 * tr.z, style, lw=0.8, label=label)
        margin = stepping_margin(tr.f_hor, tr.f_ver, tr.machine.machine_mass_kg, tr.machine.friction)
        ax[3].plot(*_blocks(tr.t, margin, np.min), lw=1.0, label=f"{label} (min per 0.1 s)")
    ax[2].plot(tr_s.t, tr_s.control["damper1"]["c_Ns_per_m"], color="C1", label="c(t), both dampers")
    ax[2].axhline(tr_p.design.c, color="C0", lw=0.8, label="passive c")
    ax[0].set_ylabel("x (mm)"), ax[1].set_ylabel("z (mm)"), ax[2].set_ylabel("c (N s/m)")
    ax[3].set_ylabel("stepping margin (N)"), ax[3].axhline(0, color="k", lw=0.5)
    ax[3].set_xlabel("t (s)"), ax[3].set_xlim(0, tr_p.t[-1])
    for a in ax[:3]:
        a.set_xlim(0, 3)
    ax[2].set_xlabel("t (s)")
    for a in ax:
        a.legend(loc="upper right", fontsize=8)
    ax[0].set_title("(a) the paper's f3 design, passive and with the shipped schedule (rig machine)")
    paths.append(_save(fig, png_dir / "semiactive_a.png", dpi))

    b = out["b"]
    fig, ax = plt.subplots(1, 3, figsize=(10, 3.6))
    labels = ["passive", "semi-active"]
    x = np.arange(2)

    def bars(a, values):
        a.bar(x, values, color=["C0", "C1"])
        for i, v in enumerate(values):
            a.annotate(f"{v:.2f}", (i, v), ha="center", va="bottom", fontsize=8)
        a.set_xticks(x, labels)

    bars(ax[0], [b["passive"]["f3"], b["semiactive"]["f3"]])
    ax[0].set_ylabel("f3 (1/m), nominal case")
    ax[0].set_title(f"GA on the nominal case ({out['budget']['population']} x {out['budget']['generations']})",
                    fontsize=9)
    r = b["robust"]
    worst = [r["passive"]["f3_worst"], r["semiactive"]["f3_worst"]]
    bars(ax[1], [w if w is not None else 0.0 for w in worst])
    ax[1].set_ylabel("f3 (1/m), worst load case (0: dead)")
    title = f"GA on the worst case ({out['budget']['robust_population']} x {out['budget']['robust_generations']})"
    ax[1].set_title(title, fontsize=9)
    bars(ax[2], [r["passive"]["stepping_margin_worst_N"] or 0.0, r["semiactive"]["stepping_margin_worst_N"] or 0.0])
    ax[2].set_ylabel("stepping margin (N), worst load case"), ax[2].set_title(title, fontsize=9)
    fig.suptitle(f"(b) best semi-active against best passive at the same budget, seed {out['seed']}")
    paths.append(_save(fig, png_dir / "semiactive_b.png", dpi))

    sc, fbk = trajs["c"]
    fig, ax = plt.subplots(2, 1, figsize=(8, 5), sharex=True)
    for tr, label in ((sc, "schedule"), (fbk, "amplitude feedback")):
        ax[0].plot(*_blocks(tr.t, 1e3 * np.hypot(tr.x, tr.z), np.max), lw=1.0, label=f"{label} (max per 0.1 s)")
        ax[1].plot(tr.t, tr.control["damper1"]["s"], lw=0.9, label=label)
    ax[0].set_ylabel("radial (mm)"), ax[1].set_ylabel("damper state s"), ax[1].set_xlabel("t (s)")
    ax[0].legend(fontsize=8), ax[1].legend(fontsize=8)
    ax[0].set_title("(c) each law's best parameters for the paper's f3 design")
    paths.append(_save(fig, png_dir / "semiactive_c.png", dpi))

    d = out["d"]
    fig, ax = plt.subplots(1, 2, figsize=(8, 3.4))
    ax[0].plot([1e3 * r["tau_s"] for r in d["tau"]], [r["gain_pct"] for r in d["tau"]], "o-")
    ax[0].set_xlabel("response time tau_s (ms)"), ax[0].set_ylabel("f3 gain over best passive (%)")
    ax[1].plot([1e3 * r["delay_s"] for r in d["delay"]], [r["gain_pct"] for r in d["delay"]], "o-", color="C2")
    ax[1].set_xlabel("sensing delay (ms)"), ax[1].set_ylabel("f3 gain over passive f3 design (%)")
    ax[0].set_title("(d) schedule (b)", fontsize=9), ax[1].set_title("feedback (c)", fontsize=9)
    paths.append(_save(fig, png_dir / "semiactive_d.png", dpi))

    fig, ax = plt.subplots(2, 1, figsize=(8, 5), sharex=True)
    for name, tr in trajs["e"].items():
        for dname, s in tr.control.items():
            ax[0].plot(*_blocks(tr.t, np.abs(s["force_N"]), np.max), lw=1.0, label=f"{dname}, {name}")
            ax[1].plot(*_blocks(tr.t, s["power_W"], np.mean), lw=1.0, label=f"{dname}, {name}")
    ax[0].set_ylabel("|force| (N), max per 0.1 s"), ax[1].set_ylabel("power (W), mean per 0.1 s")
    ax[1].set_xlabel("t (s)")
    ax[0].legend(fontsize=7, ncol=2), ax[0].set_title("(e) the best semi-active design's dampers")
    paths.append(_save(fig, png_dir / "semiactive_e.png", dpi))
    return paths


def _blocks(t, y, fn, block_s: float = 0.1):
    """(t, fn(y)) over consecutive blocks of block_s: an envelope a reader can see at 15 Hz."""
    n = max(1, int(round(block_s / (t[1] - t[0]))))
    m = len(y) // n * n
    return t[:m:n] + block_s / 2, fn(y[:m].reshape(-1, n), axis=1)


def _save(fig, path: Path, dpi: int) -> Path:
    if dpi >= 100:  # the published figures (--quick draws them small and plain: the same code, cheaply)
        fig.tight_layout()
    fig.savefig(path, dpi=dpi)
    import matplotlib.pyplot as plt
    plt.close(fig)
    return path


def tables(out: dict) -> str:
    a, b, c, d = out["a"], out["b"], out["c"], out["d"]
    keys = TABLE + ("f_hor_max_N", "f_ver_max_N", "f_max_N")
    lines = ["(a) paper f3 design | passive | scheduled"]
    lines += [f"  {k:<22} {a['passive'][k]:10.4g} {a['scheduled'][k]:10.4g}" for k in keys]
    lines += ["", "(b) best by GA | f3 | margin N | over the load set: lowest f3 (its case) | lowest margin N (its case) "
                  "| evals | s | design | dead in"]

    def b_row(name, r):
        return (f"  {name:<11} {r['f3']:8.3f} {r['stepping_margin_N']:8.2f} {r['f3_worst']:8.3f} "
                f"({r['f3_worst_case']}) {r['stepping_margin_worst_N']:8.2f} ({r['margin_worst_case']}) "
                f"{r['evaluations']:5d} {r['seconds']:6.1f}  {r['design']} dead: {r['dead_cases']}")
    lines += [b_row(name, b[name]) for name in ("passive", "semiactive")]
    lines += ["  robust (GA on the worst case of the load set):"]
    lines += [b_row(name, b["robust"][name]) for name in ("passive", "semiactive")]
    lines += ["", "(c) law for the f3 design | f3 | margin N | f3 worst | designs/s | law"]
    for name in ("schedule", "feedback"):
        r = c[name]
        law = {k: r["design"][k] for k in LAW}
        lines.append(f"  {name:<9} {r['f3']:8.3f} {r['stepping_margin_N']:8.2f} {r['f3_worst']:8.3f} "
                     f"{r['designs_per_s']:8.1f}  {law}")
    lines += ["", "(d) tau_s ms | f3 | gain % (over best passive)"]
    lines += [f"  {1e3 * r['tau_s']:5.0f} {r['f3']:8.3f} {r['gain_pct']:+7.2f} {r['status']}" for r in d["tau"]]
    lines += ["    delay ms | f3 | gain % (over passive f3 design)"]
    lines += [f"  {1e3 * r['delay_s']:5.0f} {r['f3']:8.3f} {r['gain_pct']:+7.2f} {r['status']}" for r in d["delay"]]
    lines += ["", "(e) case, damper | force max N | c max | v max m/s | power max W | mean W | mean on W | J | on s"]
    for case, dampers in out["e"].items():
        for dname, s in dampers.items():
            lines.append(f"  {case:<14} {dname} {s['force_max_N']:8.1f} {s['c_max_Ns_per_m']:7.0f} "
                         f"{s['velocity_max_m_s']:6.3f} {s['power_max_W']:8.1f} {s['power_mean_W']:7.2f} "
                         f"{s['power_mean_on_W']:7.2f} {s['energy_J']:7.1f} {s['on_s']:5.2f}")
    return "\n".join(lines)


def throughput(n: int = 32, repeats: int = 3, budget: dict = FULL) -> dict:
    """Designs/s of the schedule (one batched rollout) and of the feedback law (stepped from Python),
    n designs per call, the best of `repeats` calls taken in turn (a shared machine's load varies)."""
    semi, fb = load_model("washer2d_semiactive"), load_model("washer2d_feedback")
    machine = rig(semi)
    f3 = preset("paper-f3").as_dict()
    best = {"schedule": 0.0, "feedback": 0.0}
    for _ in range(repeats):
        for name, twin in (("schedule", semi), ("feedback", fb)):
            best[name] = max(best[name], designs_per_s(twin, twin.design.replace(**f3), machine, n, budget))
    for name, v in best.items():
        print(f"{name:<9} {v:6.1f} designs/s ({n} designs per call, best of {repeats})")
    return best


def convergence(steps_s=(0.005, 0.0025, 0.002, 0.001), cases: int | None = None, budget: dict | None = None) -> list[dict]:
    """The largest error of the scheduled damper against the reference, per case and step (the
    first `cases` cases; None: all); budget: run each case on its profile and windows instead, the
    reference at rtol 1e-6 (--quick: the code, not the accuracy)."""
    sys.path.insert(0, str(Path(__file__).resolve().parent.parent / "tests"))
    from reference_ode import paper_group, reference_metrics
    from test_semiactive import CASES, KEYS

    from twin import SimOptions
    from twin.core.design import Design
    from twin.core.metrics import Windows

    semi = load_model("washer2d_semiactive")
    rows = []
    for six, c_high, schedule, profile in CASES[:cases]:
        twin = with_numeric(semi, "tau_s", schedule.tau_s)
        d = twin.design.replace(**six, c_hi=c_high, on=float(schedule.on_rpm), off=float(schedule.off_rpm))
        windows = Windows(transient=(0.0, 5.0), steady=(6.0, 8.0)) if profile.kind == "updown" else Windows()
        if budget is not None:
            profile, windows = run_of(budget)
        paper = Design(**six)
        ref = reference_metrics(paper, twin.machine, profile, windows,
                                group=paper_group(paper, twin.machine, schedule, c_high),
                                **({} if budget is None else {"rtol": 1e-6, "atol": 1e-9}))
        mgfc = twin.machine.machine_mass_kg * 9.81 * twin.machine.friction
        for dt in steps_s:
            got = evaluate(twin, [d], twin.machine, profile=profile, windows=windows,  # the reference's machine
                           options=SimOptions(timestep_s=dt, check_step="never"))[0]
            err = max(abs(getattr(got, k) / getattr(ref, k) - 1) for k in KEYS)
            rows.append({"case": f"{six['k']:g}/{c_high:g}/{schedule}", "dt_s": dt, "max_rel_error": err,
                         "margin_error_of_Mgfc": abs(got.stepping_margin_N - ref.stepping_margin_N) / mgfc})
            print(f"{rows[-1]['case']:<60} dt {1e3 * dt:4.1f} ms  measures {100 * err:6.3f} %  "
                  f"margin {100 * rows[-1]['margin_error_of_Mgfc']:6.3f} % of M g fc")
    return rows


def main(argv=None) -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--quick", action="store_true", help="tiny GA budgets and one point per sweep (seconds; the tests)")
    p.add_argument("--out", default="recordings/semiactive", help="folder for semiactive_study.json")
    p.add_argument("--png-dir", default=None, help="folder for the five figures (default docs; with --quick: OUT)")
    p.add_argument("--convergence", action="store_true", help="the schedule against the reference at four steps")
    p.add_argument("--throughput", action="store_true", help="designs/s of the schedule and the feedback law")
    args = p.parse_args(argv)
    if args.convergence:
        convergence(*(((0.005,), 1, QUICK) if args.quick else ()))
        return 0
    if args.throughput:
        throughput(*((2, 1, QUICK) if args.quick else ()))
        return 0
    budget = QUICK if args.quick else FULL
    t0 = time.perf_counter()
    out, trajs = study(budget)
    out["seconds"] = time.perf_counter() - t0
    out["command"] = "python scripts/semiactive_study.py" + (" --quick" if args.quick else "")
    png_dir = Path(args.png_dir or (args.out if args.quick else "docs"))
    Path(args.out).mkdir(parents=True, exist_ok=True)
    png_dir.mkdir(parents=True, exist_ok=True)
    write_json(Path(args.out) / "semiactive_study.json", out)
    for path in figures(out, trajs, png_dir, dpi=20 if args.quick else 110):
        print(f"figure {path}")
    print(tables(out))
    print(f"\n{out['command']}: {out['seconds']:.0f} s", file=sys.stderr)
    json.dumps(out)  # every value serialisable
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
