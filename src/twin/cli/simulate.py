"""twin simulate: one design through a spin-up; the paper's measures as a table, JSON and CSV."""

from __future__ import annotations

import math
import sys

import numpy as np

from twin.cli import common
from twin.core.errors import InputError
from twin.core.metrics import FEET_LABELS, LABELS, METRIC_KEYS, compute_metrics, stepping_margin
from twin.core.output import atomic_write_text, write_csv, write_json
from twin.core.profiles import RPM


def add_parser(sub):
    p = sub.add_parser("simulate", description="Simulate one design through a spin profile and print the paper's measures.")
    common.add_model_args(p)
    common.add_profile_args(p)
    common.add_loads_args(p)
    g = p.add_argument_group("output")
    common.add_output_args(g, json="write design, machine, profile, metrics and status as JSON")
    g.add_argument("--csv", help="write the trajectory (t, x, z, spin, cabinet forces) as CSV")
    g.add_argument("--export", help="write the model with this design and machine as MJCF")
    common.add_output_args(g, record="write a rerun recording (3D scene, time series, report); open it with "
                                     "`.venv/bin/rerun PATH.rrd` (the printed line says how)",
                           spawn="with --record: open the recording in the rerun viewer")
    p.set_defaults(run=run)


def control_dict(twin, traj, series: bool = True) -> dict | None:
    """The law, its parameters with this design, each damper's peaks and (series) its u, s, c,
    force and power at every sample; None for a passive model."""
    law = twin.contract.control
    if law is None:
        return None
    from twin.model.control import PARAMETERS

    params = twin.control_values(traj.design)
    out = {"law": law.law, "dampers": list(law.dampers),
           "parameters": {k: {"value": v, "unit": PARAMETERS[k][0]} for k, v in params.items()},
           "summary": {d: damper_summary(traj, d) for d in traj.control}}
    if series:
        out["series"] = {d: {k: v.tolist() for k, v in s.items()} for d, s in traj.control.items()}
    return out


def damper_summary(traj, damper: str) -> dict:
    """What sizes a real damper: its largest force and coefficient, the largest and mean power it
    dissipates and the energy over the run, and the share of the run it was commanded on."""
    s = traj.control[damper]
    dt = traj.dt
    return {"force_max_N": float(np.max(np.abs(s["force_N"]))), "c_max_Ns_per_m": float(np.max(s["c_Ns_per_m"])),
            "power_max_W": float(np.max(s["power_W"])), "power_mean_W": float(np.mean(s["power_W"])),
            "energy_J": float(np.sum(s["power_W"]) * dt), "on_share": float(np.mean(s["u"]))}


def result_dict(twin, traj, metrics, windows, options) -> dict:
    out = {
        "model": twin.where,
        "design": traj.design.as_dict(),
        "machine": traj.machine.as_dict(),
        "profile": traj.profile.as_dict(),
        "windows": windows.as_dict(),
        "integrator": options.describe(twin),
        "metrics": metrics.as_dict(),
        "status": metrics.status,  # the run's, or no_motion: a clean run without measures
        "message": traj.message or metrics.message,
        "run": {"rest_offset": list(traj.rest_offset), "spin_error_max_rpm": traj.spin_error_max / RPM,
                "step_check": traj.step_check, "tension": traj.tension_note, **_engine(options)},
    }
    control = control_dict(twin, traj)
    if control is not None:
        out["control"] = control
    return out


def _engine(options) -> dict:
    """Which engine and device ran, for the warp engine (the C engines agree: docs/usage.md#determinism)."""
    if options.engine != "warp":
        return {}
    from twin.sim import warp_engine

    return {"engine": "warp", "device": warp_engine.describe()}


def trajectory_columns(traj) -> dict[str, np.ndarray]:
    return {
        "t_s": traj.t, "x_mm": traj.x * 1e3, "z_mm": traj.z * 1e3, "spin_rpm": traj.spin / RPM,
        "spin_command_rpm": traj.spin_command / RPM, "f_hor_N": traj.f_hor, "f_ver_N": traj.f_ver,
        "stepping_margin_N": stepping_margin(traj.f_hor, traj.f_ver, traj.machine.machine_mass_kg,
                                             traj.machine.friction),
        "ax_m_s2": traj.acc[:, 0], "ay_m_s2": traj.acc[:, 1], "az_m_s2": traj.acc[:, 2],
    } | {f"{d}_{k}": v for d, series in traj.control.items() for k, v in series.items()}


def format_table(result: dict) -> str:
    d, m, pr = result["design"], result["machine"], result["profile"]
    lines = [
        f"model   {result['model']}",
        "design  " + "  ".join(f"{k}={v:.6g}" for k, v in d.items()),
        "machine " + "  ".join(f"{k}={v:.6g}" for k, v in m.items()),
        "profile " + "  ".join(f"{k}={v}" for k, v in pr.items()),
        f"status  {result['status']}" + (f" ({result['message']})" if result["message"] else ""),
    ]
    integ = result["integrator"]
    lines.insert(4, f"run     {integ['name']} at {integ['timestep_s']:g} s, gravity {'on' if integ['gravity'] else 'off'}"
                 + (f"; rest pose {', '.join(f'{v:+.4g}' for v in result['run']['rest_offset'])} from the drawn one "
                    "(m, rad)" if any(result["run"]["rest_offset"]) else "")
                 + (f"; warp engine on {result['run']['device']}" if "device" in result["run"] else ""))
    if result["status"] == "ok":
        lines.append("")
        for k in METRIC_KEYS:
            v = result["metrics"][k]
            text = ("pass" if v else "FAIL (the cabinet can step)") if k == "stepping_ok" else f"{v:10.4f}"
            lines.append(f"  {LABELS[k]:<26} {text}")
        metrics = result["metrics"]
        for k, label in FEET_LABELS.items():
            if k in metrics:
                v = metrics[k]
                lines.append(f"  {label:<26} {('yes' if v else 'no') if isinstance(v, bool) else f'{v:10.4f}'}")
        for k in sorted(k for k in metrics if k.endswith("_min_normal_N")):
            lines.append(f"  {'least normal, ' + k[:-len('_min_normal_N')] + ' (N)':<26} {metrics[k]:10.4f}")
    control = result.get("control")
    if control:
        lines.insert(5, f"control {control['law']} on {', '.join(control['dampers'])}: " + "  ".join(
            f"{k}={p['value']:g} {p['unit']}" for k, p in control["parameters"].items()))
        if result["status"] == "ok":
            lines.append("")
            for d, s in control["summary"].items():
                lines.append(f"  {d}: force up to {s['force_max_N']:.1f} N, c up to {s['c_max_Ns_per_m']:.0f} N s/m, "
                             f"power up to {s['power_max_W']:.1f} W (mean {s['power_mean_W']:.2f} W, "
                             f"{s['energy_J']:.1f} J), commanded on {100 * s['on_share']:.1f} % of the run")
    return "\n".join(lines)


def run(args) -> int:
    from twin.sim.simulation import simulate

    twin, design, machine = common.model_design_machine(args)
    profile, windows, options = common.profile_windows_options(args)
    loads, how = common.load_set(args, twin, machine, profile, windows)
    if loads is not None:
        return _run_loads(args, twin, design, machine, profile, windows, options, loads, how)
    common.check_outputs(args, (args.csv, "--csv"), (args.export, "--export"), record=False)
    record_problem = _check_record(args)
    # the export is made before the run: one that cannot be written stops the command before the work
    exported = twin.export_xml(design, machine, gravity=options.gravity, timestep_s=options.timestep_s,
                               integrator=options.integrator) if args.export else None
    traj = simulate(twin, design, machine, profile, options)[0]
    metrics = compute_metrics(traj, windows)
    result = result_dict(twin, traj, metrics, windows, options)
    if args.json:
        write_json(args.json, result)
    if args.csv:
        write_csv(args.csv, trajectory_columns(traj))
    if exported is not None:
        atomic_write_text(args.export, exported)
    print(format_table(result))
    agree = metrics.extra.get("criterion_agrees")
    if agree is False:
        e = metrics.extra
        moved = " and ".join(w for w, k in (("walked", "walked"), ("turned", "turned")) if e.get(k)) or "held"
        print("warning: the stepping criteria and the cabinet's feet disagree on this run "
              f"(criteria {'pass' if metrics.stepping_ok else 'fail'}, the cabinet {moved})", file=sys.stderr)
    if record_problem:  # the results asked for are written; now say why there is no recording (status 2)
        raise record_problem
    if args.record:
        from twin.recording import record_simulation
        record_simulation(args.record, twin, traj, metrics, windows, spawn=args.spawn,
                          units={v.name: v.unit for v in twin.variables})
        from twin.recording.files import written
        print(written(args.record))
    print(next_step(args), file=sys.stderr)
    return 0 if metrics.status == "ok" else 3


def next_step(args) -> str:
    """One line on what to try next (stderr: the results above stay the output), as a command that
    works where it is printed: the executable that ran, the model, machine and options just used,
    and an output path in an existing folder that replaces nothing."""
    if not args.record:
        again = common.command_line("simulate", *common.carried_options(args, "simulate"), "--record",
                                    common.free_path("run", ".rrd"))
        return f"next: {again}  records this run for the rerun viewer (or try the tour in README.md)"
    ga = common.command_line("optimize", *common.carried_options(args, "optimize", design=False), "--fitness", "f3",
                             "--population", "20", "--generations", "10", "--record",
                             common.free_path("ga", ".rrd", near=args.record))
    return f"next: {ga}  searches this model for a better design (README.md: A tour)"


def _run_loads(args, twin, design, machine, profile, windows, options, loads, how) -> int:
    """One design in every case of a load set: one batched simulation, a table per case and the aggregate."""
    from twin.evaluation.loads import expand, group
    from twin.sim.simulation import simulate

    single = [o for o, v in (("--csv", args.csv), ("--export", args.export), ("--record", args.record)) if v]
    if single:
        raise InputError(f"{single[0]} writes one run; with --loads give --json, or run a case alone with --set")
    common.check_outputs(args, record=False)
    designs, machines, profiles = expand(loads, [design], [machine], [profile])
    trajs = simulate(twin, designs, machines, profiles, options)
    metrics = [compute_metrics(tr, windows) for tr in trajs]
    result = group(loads, metrics, how)[0]
    cases = [{"name": c.name, "weight": c.weight, "machine": tr.machine.as_dict(), "profile": tr.profile.as_dict(),
              "status": m.status, "message": tr.message or m.message, "metrics": m.as_dict()}
             for c, tr, m in zip(loads.cases, trajs, metrics)]
    out = {"model": twin.where, "design": design.as_dict(), "machine": machine.as_dict(), "profile": profile.as_dict(),
           "windows": windows.as_dict(), "integrator": options.describe(twin), "loads": loads.as_dict(),
           "aggregate": how, "fitness": {f: result.fitness(f) for f in ("f1", "f2", "f3")},
           "metrics": result.as_dict(), "cases": cases}
    if args.json:
        write_json(args.json, out)
    print(format_loads_table(out))
    return 0 if all(m.status == "ok" for m in metrics) else 3


def format_loads_table(result: dict) -> str:
    """Per case: unbalance, speed, status, f3, stepping margin, radial max, spin-up; then the aggregate."""
    head = f"{'case':<22} {'weight':>6} {'m_u kg':>7} {'rpm':>6} {'status':<18} {'f3':>8} {'margin N':>9} " \
           f"{'radial mm':>9} {'spin-up s':>9}"
    lines = [f"model   {result['model']}", "design  " + "  ".join(f"{k}={v:.6g}" for k, v in result["design"].items()),
             "", head]
    for c in result["cases"]:
        m = c["metrics"]
        cells = [f"{m[k]:>{w}.{d}f}" if m[k] is not None and math.isfinite(m[k]) else f"{'-':>{w}}"
                 for k, w, d in (("f3", 8, 3), ("stepping_margin_N", 9, 2), ("radial_max_mm", 9, 3),
                                 ("spin_up_s", 9, 3))]
        lines.append(f"{c['name']:<22} {c['weight']:>6.3g} {c['machine']['unbalance_mass_kg']:>7.3f} "
                     f"{c['profile']['rpm']:>6.0f} {c['status']:<18} " + " ".join(cells))
    agg = result["metrics"]
    dead = agg["dead_cases"]
    lines += ["", f"{result['aggregate']} over {len(result['cases'])} cases: f3 {result['fitness']['f3']:.4f}"
              f"  (f1 {result['fitness']['f1']:.4f}  f2 {result['fitness']['f2']:.4f}); stepping margin "
              f"{agg['stepping_margin_N']:.2f} N; " + (f"DEAD in {', '.join(dead)}" if dead else "alive in every case")]
    lines += [f"  {c['name']}: {c['message']}" for c in result["cases"] if c["message"]]
    return "\n".join(lines)


def _check_record(args) -> InputError | None:
    """Check --record before simulating. A bad path fails at once unless other results were asked
    for: then those are still written and the error comes after them (exit status 2 either way)."""
    if not args.record:
        return None
    from twin.recording import check_path  # check_writable plus the .rrd suffix
    try:
        check_path(args.record, "--record")
    except InputError as e:
        if args.json or args.csv or args.export:
            return e
        raise
    return None
