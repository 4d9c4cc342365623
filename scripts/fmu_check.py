"""The twin's FMU against `twin simulate`: fmpy, as the FMI master, drives the FMU through the paper's 12 s
spin-up and every output is compared with twin's own trajectory of the same design, machine and profile.

    .venv/bin/python scripts/fmu_check.py [--model washer2d] [--duration 12] [--quick]

Two masters: `twin's commands` gives the FMU the commands twin's rollout holds over each step (the profile
at the step's midpoint, with its rate as the servo's feed-forward; twin.studies.fmu.input_table), at a
communication step of one timestep, and must give twin's trajectory (the target: within 1e-6); `sampled`
is what a master that knows only the speed command gives it (the profile at each communication point, no
feed-forward): how far that lag moves the run. The motor torque is twin's one definition of it, the
drive's mean over the timestep that ended at each point (twin.sim.drive), checked against the
trajectory's drive_torque like every other output. --machine runs another machine (a JSON file, or
--set kp=13 --set ki=240: a PI speed loop). Prints a table, the FMU's wall time per run and the MuJoCo
steps' alone. Needs the test extra (pythonfmu, fmpy).
"""

from __future__ import annotations

import argparse
import sys
import tempfile
import time
from pathlib import Path

import mujoco
import numpy as np

from twin.cli import common
from twin.core.errors import TwinError
from twin.core.metrics import stepping_margin
from twin.core.profiles import SpinProfile
from twin.sim.simulation import SimOptions, simulate
from twin.studies.fmu import build_fmu, input_table

UNITS = {"tub_x": ("m", 1e3, "mm"), "tub_z": ("m", 1e3, "mm"), "drum_speed_true": ("rad/s", 1.0, "rad/s"),
         "drum_angle": ("rad", 1.0, "rad"), "f_hor": ("N", 1.0, "N"), "f_ver": ("N", 1.0, "N"),
         "stepping_margin": ("N", 1.0, "N"), "stepping_margin_min": ("N", 1.0, "N"),
         "motor_torque_true": ("N m", 1.0, "N m")}


def main(argv: list[str] | None = None) -> int:
    import fmpy

    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--model", default="washer2d")
    ap.add_argument("--duration", type=float, default=12.0)
    ap.add_argument("--quick", action="store_true", help="a 2 s spin-up (the test suite's run)")
    ap.add_argument("--machine", default=None, help="the machine (a shipped name or a JSON file; default the model's)")
    ap.add_argument("--set", action="append", default=[], metavar="NAME=VALUE",
                    help="a design variable or machine value, as twin's --set, e.g. ki=240")
    args = ap.parse_args(argv)
    if args.quick:
        args.duration = 2.0
    try:
        twin, design, machine = common.model_design_machine(args)
        profile = SpinProfile(duration_s=args.duration)
    except TwinError as e:
        print(f"fmu_check: error: {common.render(str(e))}", file=sys.stderr)
        return 2
    traj = simulate(twin, design, machine, profile, SimOptions())[0]
    model = twin.compile(design, machine)
    with tempfile.TemporaryDirectory() as tmp:
        built = build_fmu(twin, Path(tmp) / "twin.fmu", design=design, machine=machine)
        dt = built.timestep_s
        exact = input_table(profile, dt)
        sampled = exact.copy()
        sampled["drum_speed_command"] = profile.omega(sampled["time"])
        sampled["drum_acceleration_command"] = 0.0
        runs = {}
        for name, table in (("twin's commands", exact), ("sampled", sampled)):
            t0 = time.perf_counter()
            runs[name] = fmpy.simulate_fmu(str(built.path), stop_time=args.duration, output_interval=dt, input=table)
            runs[name + " s"] = time.perf_counter() - t0
    margin = stepping_margin(traj.f_hor, traj.f_ver, machine.machine_mass_kg, machine.friction)
    want = {"tub_x": traj.x, "tub_z": traj.z, "drum_speed_true": traj.spin, "drum_angle": traj.angle,
            "f_hor": traj.f_hor, "f_ver": traj.f_ver, "stepping_margin": margin,
            "stepping_margin_min": np.minimum.accumulate(margin), "motor_torque_true": traj.drive_torque}
    loop = (f", speed loop kp {machine.speed_kp_Nms:g} N m s/rad, ki {machine.speed_ki_Nm:g} N m/rad"
            if machine.speed_kp_Nms or machine.speed_ki_Nm else "")
    print(f"{twin.where}: {args.duration:g} s spin-up to {profile.rpm:g} rpm, {len(traj.t)} points at dt = {dt:g} s, "
          f"machine {machine.group_mass_kg:g} kg group, unbalance {machine.unbalance_mass_kg:g} kg{loop}; "
          f"status {traj.status}")
    data = mujoco.MjData(model)
    t0 = time.perf_counter()
    mujoco.mj_step(model, data, nstep=len(traj.t) - 1)
    alone = time.perf_counter() - t0
    took = runs["twin's commands s"]
    print(f"FMU {built.identifier}: fmpy runs {took:.2f} s and {runs['sampled s']:.2f} s (start-up included); "
          f"the {len(traj.t) - 1} MuJoCo steps alone {alone:.3f} s")
    print(f"{'output':<22} {'largest |output|':>18} {'twin commands: max |FMU - twin|':>34} {'sampled: max |FMU - twin|':>28}")
    for key, ref in want.items():
        unit, scale, shown = UNITS[key]
        exact_err = float(np.max(np.abs(runs["twin's commands"][key] - ref)))
        lag = f"{float(np.max(np.abs(runs['sampled'][key] - ref))) * scale:.3g} {shown}"
        print(f"{key:<22} {float(np.max(np.abs(ref))) * scale:>14.4g} {shown:<5} {exact_err:>26.2e} {unit:<7} {lag:>28}")
    steady = traj.t >= args.duration - 2.0
    amp = {name: [float(np.ptp(x[steady])) / 2 * 1e3 for x in (r["tub_x"], r["tub_z"])]
           for name, r in (("twin", {"tub_x": traj.x, "tub_z": traj.z}), ("sampled", runs["sampled"]))}
    print(f"steady amplitudes over the last 2 s (x, z): twin {amp['twin'][0]:.3f}, {amp['twin'][1]:.3f} mm; "
          f"the sampled master's {amp['sampled'][0]:.3f}, {amp['sampled'][1]:.3f} mm")
    worst = max(float(np.max(np.abs(runs["twin's commands"][k] - v))) for k, v in want.items())
    print(f"worst difference with twin's commands: {worst:.2e} (target 1e-6): "
          + ("PASS" if worst < 1e-6 else "FAIL"))
    return 0 if worst < 1e-6 else 1


if __name__ == "__main__":
    raise SystemExit(main())
