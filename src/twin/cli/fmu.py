"""twin fmu: one design of a model as a co-simulation FMU (FMI 2.0) for Simulink, Modelica or any FMI master."""

from __future__ import annotations

import sys

from twin.cli import common
from twin.core import names


def add_parser(sub):
    p = sub.add_parser("fmu", description="Write one design of a model, on one machine, as an FMI 2.0 co-simulation "
                                          "FMU: its input is the drum's speed command (and its rate, the servo's "
                                          "feed-forward), its outputs the drum speed and motor torque, the tub's "
                                          "travel, the cabinet forces and the stepping margins. The FMU carries the "
                                          "model's MJCF and its files; it runs the twin package, which must be "
                                          "installed in the Python that runs it (building needs pip install -e "
                                          "'.[fmu]').")
    common.add_model_args(p)
    g = p.add_argument_group("integration (default: the model's own <option>; the shipped models: RK4 at 5 ms)")
    g.add_argument("--dt", type=float, default=None,
                   help="timestep in s, overriding the model's: the FMU's communication step must be a whole "
                        "multiple of it")
    g.add_argument("--integrator", default=None, choices=sorted(names.INTEGRATORS), help="overriding the model's")
    g.add_argument("--gravity", dest="gravity", action="store_const", const=True, default=None,
                   help="simulate with gravity (-9.81 z unless the model's <option gravity> gives another)")
    g.add_argument("--no-gravity", dest="gravity", action="store_const", const=False,
                   help="simulate without gravity, whatever the model's <option> says")
    p.add_argument("--out", required=True, metavar="PATH.fmu", help="the FMU to write")
    p.set_defaults(run=run)


def run(args) -> int:
    from twin.core.errors import InputError
    from twin.sim.options import SimOptions
    from twin.studies.fmu import REQUIREMENT, build_fmu

    if args.dt is not None and not (args.dt > 0):
        raise InputError(f"--dt must be > 0 s, got {args.dt}")
    twin, design, machine = common.model_design_machine(args)
    built = build_fmu(twin, args.out, design, machine,
                      SimOptions(timestep_s=args.dt, integrator=args.integrator, gravity=args.gravity))
    print(f"wrote {built.path} (FMI 2.0 co-simulation, model identifier {built.identifier})")
    print(f"  model    {twin.where}")
    print("  design   " + "  ".join(f"{k}={v:.6g}" for k, v in design.items()))
    print("  machine  " + "  ".join(f"{k}={v:.6g}" for k, v in machine.as_dict().items()))
    print(f"  inputs   {', '.join(built.inputs)}")
    print(f"  outputs  {', '.join(built.outputs)}")
    print(f"  step     {built.timestep_s:g} s: the communication step must be a whole multiple of it; "
          f"{built.envelope_note}")
    print(f"note: {REQUIREMENT}", file=sys.stderr)
    return 0
