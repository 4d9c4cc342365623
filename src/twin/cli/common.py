"""Options shared by several subcommands: model, design, machine, profile, windows, integrator."""

from __future__ import annotations

import argparse
import sys
from pathlib import Path
from typing import TYPE_CHECKING

from twin.core import design as design_mod
from twin.core import machine as machine_mod
from twin.core import names
from twin.core.design import Design, preset
from twin.core.errors import InputError, parse_number
from twin.core.machine import Machine

if TYPE_CHECKING:  # the model, simulation and profiles (mujoco, numpy) load when a command runs
    from twin.core.metrics import Windows
    from twin.model.twin_model import TwinModel
    from twin.core.profiles import SpinProfile
    from twin.sim.simulation import SimOptions


def number(text: str, what: str) -> float:
    return parse_number(text, what)


def window(text: str) -> tuple[float, float]:
    try:
        a, b = text.split(":")
        return float(a), float(b)
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected A:B in seconds, got {text!r}") from None


def add_model_args(p: argparse.ArgumentParser, design: bool = True, design_default: str = "the model's own") -> None:
    g = p.add_argument_group("model")
    g.add_argument("--model", help="MJCF file or shipped model name (default: washer2d)")
    if design:
        g.add_argument("--design", help=f"design preset: {', '.join(design_mod.PRESETS)} (default: {design_default})")
    g.add_argument("--machine", help="machine JSON file, a shipped machine (rig, paper-sim), or 'model' for the "
                                     "model file's own (default: rig for the shipped models of the paper's rig, "
                                     "washer2d, washer3d and washer2d_floor; else the model's own)")
    g.add_argument("--set", action="append", default=[], metavar="NAME=VALUE",
                   help=f"override a design variable (the model's own: `twin inspect` lists them; the shipped "
                        f"models have {' '.join(design_mod.PAPER_VARIABLES)}) or machine parameter "
                        f"({' '.join(machine_mod.FIELDS)}); repeatable")


def add_profile_args(p: argparse.ArgumentParser) -> None:
    g = p.add_argument_group("spin profile and windows")
    g.add_argument("--profile", default="ramp",
                   help="ramp (paper eq. 3), updown (ramp, hold, stop) or a CSV file with columns t,rpm")
    g.add_argument("--rpm", type=float, default=None, help="ramp/updown: top spin speed (default 900)")
    g.add_argument("--tau", type=float, default=None, help="ramp/updown: time constant in s (default 1.8)")
    g.add_argument("--duration", type=float, default=None, help="simulated time in s (default 12, or the CSV's)")
    g.add_argument("--down-at", type=float, default=None, help="updown: time the drum starts to stop (s)")
    g.add_argument("--plateau-rpm", type=float, default=None,
                   help="ramp/updown: hold this speed setpoint first (rpm), then ramp on to --rpm")
    g.add_argument("--plateau-s", type=float, default=None,
                   help="ramp/updown: how long the plateau setpoint is held, from the start (s)")
    g.add_argument("--transient", type=window, default=(0.0, 5.0), metavar="A:B",
                   help="transient window in s (default 0:5)")
    g.add_argument("--steady", type=window, default=None, metavar="A:B",
                   help="steady window in s (default 10:12 of a 12 s run)")
    add_integration_args(p)


def add_integration_args(p: argparse.ArgumentParser) -> None:
    g = p.add_argument_group("integration (default: the model's own <option>; the shipped models: RK4 at 5 ms)")
    g.add_argument("--dt", type=float, default=None, help="timestep in s, overriding the model's")
    g.add_argument("--integrator", default=None, choices=sorted(names.INTEGRATORS), help="overriding the model's")
    g.add_argument("--gravity", dest="gravity", action="store_const", const=True, default=None,
                   help="simulate with gravity (-9.81 z unless the model's <option gravity> gives another)")
    g.add_argument("--no-gravity", dest="gravity", action="store_const", const=False,
                   help="simulate without gravity, whatever the model's <option> says")
    g.add_argument("--check-step", default="auto", choices=("auto", "always", "never"),
                   help="repeat runs at half the step to check it: auto (outside the validated envelope), always, "
                        "never (default auto)")
    g.add_argument("--threads", type=int, default=None, help="rollout threads (default: all cores)")
    g.add_argument("--engine", default="worlds", choices=("worlds", "models"),
                   help="worlds: designs written into compiled models, many per MjModel (twin.sim.engine); models: one "
                        "model compiled from the MJCF per design (same results, slower; default worlds)")


def sim_options(args) -> SimOptions:
    """The integration options on the command line (None: the model's own)."""
    from twin.sim.simulation import SimOptions

    if args.threads is not None and args.threads < 1:
        raise InputError(f"--threads must be >= 1, got {args.threads}")
    if args.dt is not None and not (args.dt > 0):
        raise InputError(f"--dt must be > 0 s, got {args.dt}")
    return SimOptions(timestep_s=args.dt, integrator=args.integrator, gravity=args.gravity, nthread=args.threads,
                      check_step=args.check_step, engine=getattr(args, "engine", "worlds"))


def resolve_machine_path(name: str) -> Path:
    from twin.model.twin_model import models_dir

    p = Path(name)
    shipped = models_dir() / f"{name}.json"
    if p.suffix != ".json" and not p.exists() and shipped.exists():
        return shipped
    return p


DEFAULT_MACHINE = "rig"  # fitted to the paper's rig (twin calibrate; models/rig.json)


def default_machine(twin: TwinModel, name: str | None) -> Machine:
    """The machine a command runs: the named one, else rig on a shipped model of the paper's rig (its
    variables are the paper's six), else the model's own."""
    from twin.model.twin_model import models_dir

    if name is None:
        shipped = Path(twin.where).resolve().parent == models_dir().resolve()
        name = DEFAULT_MACHINE if shipped and twin.variable_names == design_mod.PAPER_VARIABLES else "model"
    if name == "model":
        return twin.machine
    return Machine.load(resolve_machine_path(name), base=twin.machine)


def model_preset(twin: TwinModel, name: str) -> Design:
    """A design preset, if it sets exactly this model's variables."""
    design = preset(name)
    if design.names != twin.variable_names:
        raise InputError(f"--design {name} sets {' '.join(design.names)}; this model's variables are "
                         f"{' '.join(twin.variable_names) or 'none'} (give them with --set NAME=VALUE)")
    return design


def model_design_machine(args) -> tuple[TwinModel, Design, Machine]:
    from twin.model.twin_model import load_model

    twin = load_model(args.model)
    design = model_preset(twin, args.design) if getattr(args, "design", None) else twin.design
    machine = default_machine(twin, args.machine)
    d_changes, m_changes = {}, {}
    for item in args.set:
        if "=" not in item:
            raise InputError(f"--set expects NAME=VALUE, got {item!r}")
        name, value = (s.strip() for s in item.split("=", 1))
        if name in twin.variable_names:
            d_changes[name] = number(value, f"--set {name}")
        elif name in machine_mod.FIELDS or name in machine_mod.ALIASES:
            m_changes[name] = number(value, f"--set {name}")
        else:
            raise InputError(f"unknown --set name {name!r}; expected a design variable of this model "
                             f"({', '.join(twin.variable_names) or 'none'}) or machine parameter "
                             f"({', '.join(machine_mod.FIELDS)})")
    design = twin.check_design(design.replace(**d_changes))
    return twin, design, machine.replace(**m_changes)


def profile_windows_options(args) -> tuple[SpinProfile, Windows, SimOptions]:
    from twin.core.metrics import Windows
    from twin.core.profiles import SpinProfile

    if args.duration is not None and args.duration <= 0:
        raise InputError(f"--duration must be > 0 s, got {args.duration}")
    if args.profile != "updown" and args.down_at is not None:
        raise InputError(f"--down-at applies to --profile updown only, not {args.profile}")
    if args.profile in ("ramp", "updown"):
        profile = SpinProfile(kind=args.profile, rpm=900.0 if args.rpm is None else args.rpm,
                              tau_s=SpinProfile.tau_s if args.tau is None else args.tau,
                              duration_s=args.duration or (20.0 if args.profile == "updown" else 12.0),
                              down_at_s=args.down_at, plateau_rpm=args.plateau_rpm,
                              plateau_s=0.0 if args.plateau_s is None else args.plateau_s)
    else:
        given = [o for o, v in (("--rpm", args.rpm), ("--tau", args.tau), ("--plateau-rpm", args.plateau_rpm),
                                ("--plateau-s", args.plateau_s)) if v is not None]
        if given:
            raise InputError(f"{' and '.join(given)} shape a ramp or updown profile; a CSV profile's speeds come "
                             f"from the file ({args.profile})")
        if not Path(args.profile).exists():
            raise InputError(f"--profile {args.profile!r} is neither ramp, updown nor an existing CSV file")
        profile = SpinProfile.from_csv(args.profile, duration_s=args.duration)
    steady = args.steady or (max(0.0, profile.duration_s - 2.0), profile.duration_s)
    if args.profile == "updown" and args.steady is None:
        end = profile.down_at_s
        steady = (max(0.0, end - 2.0), end)
    windows = Windows(transient=tuple(args.transient), steady=tuple(steady))
    windows.check(profile, require_steady=args.steady is None)
    return profile, windows, sim_options(args)


def add_loads_args(p: argparse.ArgumentParser) -> None:
    g = p.add_argument_group("load set (every design runs every case; twin.evaluation.loads)")
    g.add_argument("--loads", metavar="FILE.toml",
                   help="a load set: [[case]] tables overriding machine parameters (and rpm, tau_s), each with a "
                        "weight; shipped: loads (planar models), loads3d (washer3d)")
    g.add_argument("--aggregate", default=None, choices=("worst", "mean"),
                   help="with --loads: worst (the minimum fitness over the cases, default) or mean (weighted)")


def load_set(args, twin: TwinModel, machine: Machine, profile: SpinProfile, windows: Windows):
    """The --loads set checked against this model, machine, profile and windows, and the aggregate; None
    without --loads."""
    from twin.evaluation import loads as loads_mod

    if args.loads is None:
        if args.aggregate is not None:
            raise InputError("--aggregate applies to --loads only")
        return None, None
    loads = loads_mod.load(args.loads)
    loads.check(twin, machine, profile, windows)
    return loads, args.aggregate or "worst"


def add_live_arg(group) -> None:
    """--live [URL]: stream the run into a rerun viewer as it computes (its .rrd is written as before)."""
    group.add_argument("--live", nargs="?", const="spawn", default=None, metavar="URL",
                       help="stream each step into a rerun viewer as it is computed: alone, spawn one (or use the "
                            "one on rerun's default port); with a URL, the viewer listening there (e.g. "
                            "rerun+http://127.0.0.1:9876/proxy). The run never waits for it")


def live_target(args) -> str | None:
    """The checked --live target (None: no live view)."""
    from twin.recording.live import check_target

    return check_target(getattr(args, "live", None))


def open_live(kind: str, args, **settings):
    """The run's live view (twin.recording.live.Live), or None without --live; says where it goes."""
    target = live_target(args)
    if target is None:
        return None
    from twin.recording.live import open_live as open_

    live = open_(kind, target, **settings)
    live_hint(live)
    return live


def live_hint(live) -> None:
    """One line on stderr saying where the live view goes."""
    if live is not None:
        where = "a viewer it spawns" if live.target == "spawn" else live.target
        print(f"live view: each step streams to {where} as it is computed (the run never waits for it)",
              file=sys.stderr)
