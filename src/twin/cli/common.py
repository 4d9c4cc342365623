"""Options shared by several subcommands: model, design, machine, profile, windows, integrator."""

from __future__ import annotations

import argparse
import sys
from pathlib import Path
from typing import TYPE_CHECKING

from twin.cli._flags import render  # noqa: F401  (library messages with options, for scripts too)
from twin.core import design as design_mod
from twin.core import machine as machine_mod
from twin.core import metrics as metrics_mod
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
                                     "model file's own (default: twin.default_machine, the Python API's too: rig for the shipped "
                                     "models of the paper's rig, washer2d, washer3d, washer2d_floor and the "
                                     "semi-active ones; else the model's own)")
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
    a, b = metrics_mod.TRANSIENT_S
    g.add_argument("--transient", type=window, default=None, metavar="A:B",
                   help=f"transient window in s (default {a:g}:{b:g})")
    g.add_argument("--steady", type=window, default=None, metavar="A:B",
                   help=f"steady window in s (default: the run's last {metrics_mod.STEADY_S:g} s, before the stop of "
                        "an updown profile)")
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
    g.add_argument("--beyond-declared", action="store_true",
                   help="run design values outside the ranges the model declares (twin:bounds, twin:levels) on "
                        "purpose; without it they are refused")
    g.add_argument("--engine", default="worlds", choices=("worlds", "models", "warp"),
                   help="worlds: designs written into compiled models, many per MjModel (twin.sim.engine); models: one "
                        "model compiled from the MJCF per design (same results, slower); warp: MuJoCo Warp, thousands "
                        "of designs per batch on a CUDA GPU (else the CPU), float32, within 2e-4 of the others (needs "
                        "pip install -e '.[gpu]'; default worlds)")


def sim_options(args) -> SimOptions:
    """The integration options on the command line (None: the model's own)."""
    from twin.sim.simulation import SimOptions

    if args.threads is not None and args.threads < 1:
        raise InputError(f"--threads must be >= 1, got {args.threads}")
    if args.dt is not None and not (args.dt > 0):
        raise InputError(f"--dt must be > 0 s, got {args.dt}")
    engine = getattr(args, "engine", "worlds")
    if engine == "warp":  # say now, in one line, when MuJoCo Warp is not installed
        from twin.sim import warp_engine

        warp_engine.modules()
    return SimOptions(timestep_s=args.dt, integrator=args.integrator, gravity=args.gravity, nthread=args.threads,
                      check_step=args.check_step, engine=engine, beyond_declared=args.beyond_declared)


def default_machine(twin: TwinModel, name: str | None) -> Machine:
    """twin_model.default_machine: the rule lives in the library (the API and every command run the
    same default machine); imported when used, so the command line starts without MuJoCo."""
    from twin.model.twin_model import default_machine as rule

    return rule(twin, name)


def resolve_machine_path(name: str) -> Path:
    from twin.model.twin_model import resolve_machine_path as resolve

    return resolve(name)


def model_preset(twin: TwinModel, name: str) -> Design:
    """A design preset, if it sets exactly this model's variables (on a semi-active model of the
    paper's six: those six, the law's variables keeping the model's own values)."""
    from twin.model.twin_model import paper_rig

    design = preset(name)
    if design.names != twin.variable_names and paper_rig(twin) and design.names == design_mod.PAPER_VARIABLES:
        return twin.design.replace(**design.as_dict())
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

    profile = profile_from_args(args)
    default = Windows.for_profile(profile)  # the library's defaults, not the CLI's own
    windows = Windows(transient=tuple(args.transient or default.transient), steady=tuple(args.steady or default.steady))
    windows.check(profile, require_steady=args.steady is None)
    return profile, windows, sim_options(args)


def profile_from_args(args) -> SpinProfile:
    """The spin profile the command line gives (--profile and the options that shape it)."""
    from twin.core.profiles import SpinProfile

    if args.duration is not None and args.duration <= 0:
        raise InputError(f"--duration must be > 0 s, got {args.duration}")
    if args.profile != "updown" and args.down_at is not None:
        raise InputError(f"--down-at applies to --profile updown only, not {args.profile}")
    if args.profile in ("ramp", "updown"):
        profile = SpinProfile.of_kind(args.profile, rpm=args.rpm, tau_s=args.tau, duration_s=args.duration,
                                      down_at_s=args.down_at, plateau_rpm=args.plateau_rpm, plateau_s=args.plateau_s)
    else:
        given = [o for o, v in (("--rpm", args.rpm), ("--tau", args.tau), ("--plateau-rpm", args.plateau_rpm),
                                ("--plateau-s", args.plateau_s)) if v is not None]
        if given:
            raise InputError(f"{' and '.join(given)} shape a ramp or updown profile; a CSV profile's speeds come "
                             f"from the file ({args.profile})")
        if not Path(args.profile).exists():
            raise InputError(f"--profile {args.profile!r} is neither ramp, updown nor an existing CSV file")
        profile = SpinProfile.from_csv(args.profile, duration_s=args.duration)
    return profile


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
    loads.check_free(chosen(args, twin))
    loads.check(twin, machine, profile, windows, require_steady=args.steady is None)  # a given --steady is the user's
    return loads, args.aggregate or "worst"


def chosen(args, twin: TwinModel) -> dict[str, str]:
    """The machine and profile fields the command line sets by value (field -> the option that set it):
    --set of a machine parameter, --rpm, --tau."""
    out = {}
    for item in args.set:
        name = item.split("=", 1)[0].strip()
        if name not in twin.variable_names and (name in machine_mod.FIELDS or name in machine_mod.ALIASES):
            out[machine_mod.ALIASES.get(name, name)] = f"--set {name}"
    for field, option in (("rpm", "--rpm"), ("tau_s", "--tau")):
        if getattr(args, option[2:], None) is not None:
            out[field] = option
    return out


# -- evaluation backend ---------------------------------------------------------------------------------
def add_backend_args(p: argparse.ArgumentParser) -> None:
    """--backend local|dask, --scheduler ADDRESS, --workers N, --chunk N (see backend_from_args)."""
    from twin.sim.simulation import SimOptions

    g = p.add_argument_group("evaluation backend")
    g.add_argument("--backend", choices=("local", "dask"), default=None,
                   help="where designs are simulated (default: local, or dask when --scheduler/--workers is given)")
    g.add_argument("--scheduler", metavar="ADDRESS",
                   help="Dask scheduler address (tcp://HOST:PORT) or scheduler JSON file")
    g.add_argument("--workers", type=int, metavar="N", help="start a local Dask cluster of N worker processes")
    g.add_argument("--chunk", type=int, metavar="N",
                   help=f"designs per rollout call / Dask task (default {SimOptions.chunk})")


def backend_from_args(args):
    """The backend the options ask for; InputError (one line) for a bad combination or a dead scheduler."""
    from twin.evaluation.backend import DaskBackend, LocalBackend

    kind = args.backend or ("dask" if (args.scheduler or args.workers is not None) else "local")
    if args.chunk is not None and args.chunk < 1:
        raise InputError(f"--chunk must be >= 1, got {args.chunk}")
    if kind == "local":
        if args.scheduler or args.workers is not None:
            raise InputError("--scheduler and --workers need --backend dask")
        return LocalBackend()
    if bool(args.scheduler) == (args.workers is not None):
        raise InputError("--backend dask needs exactly one of --scheduler ADDRESS or --workers N")
    # --threads (the profile options' rollout threads), when given, is what each task uses.
    return DaskBackend(scheduler=args.scheduler, workers=args.workers, chunk=args.chunk,
                       threads_per_task=getattr(args, "threads", None))


def options_with_chunk(options: SimOptions, args) -> SimOptions:
    """options with --chunk applied (designs per rollout call), when it was given."""
    import dataclasses

    return options if getattr(args, "chunk", None) is None else dataclasses.replace(options, chunk=args.chunk)


# -- output options shared by several subcommands ---------------------------------------------------------
def add_output_args(g, *, json: str | None = None, record: str | None = None, spawn: str | None = None) -> None:
    """--json PATH, --record PATH.rrd and --spawn, declared here once; each command gives its own help
    text (None: the command lacks that option). check_outputs checks what they ask for."""
    if json is not None:
        g.add_argument("--json", help=json)
    if record is not None:
        g.add_argument("--record", metavar="PATH.rrd", help=record)
    if spawn is not None:
        g.add_argument("--spawn", action="store_true", help=spawn)


def check_outputs(args, *also: tuple[str | None, str], record: bool = True) -> None:
    """Before the work: --json and the other result paths (also: (path, flag) pairs) are writable,
    at most one of them goes to standard output ("-", /dev/stdout: then what the command prints for a
    reader goes to stderr), --spawn comes with --record, and --record is a writable .rrd path
    (record=False: the command checks --record itself)."""
    from twin.core import output

    outputs = [(p, f) for p, f in ((getattr(args, "json", None), "--json"), *also) if p is not None]
    for path, flag in outputs:
        output.check_writable(path, flag)
    to_stdout = [f for p, f in outputs if output.names_stdout(p)]
    if len(to_stdout) > 1:
        raise InputError(f"{' and '.join(to_stdout)} both write to standard output; give '-' to one of them")
    if getattr(args, "spawn", False) and not getattr(args, "record", None):
        raise InputError("--spawn needs --record PATH.rrd")
    if record and getattr(args, "record", None):
        from twin.recording import check_path  # check_writable plus the .rrd suffix

        check_path(args.record, "--record")
    if to_stdout:
        output.claim_stdout()


def add_live_arg(group) -> None:
    """--live [URL]: stream the run into a rerun viewer as it computes (its .rrd is written as before)."""
    group.add_argument("--live", nargs="?", const="spawn", default=None, metavar="URL",
                       help="stream each step into a rerun viewer as it is computed: alone, spawn one (or use the "
                            "one on rerun's default port); with a URL, the viewer listening there (e.g. "
                            "rerun+http://127.0.0.1:9876/proxy). The run never waits for it")


def live_target(args) -> str | None:
    """The checked --live target (None: no live view; rerun is imported only for one)."""
    if getattr(args, "live", None) is None:
        return None
    from twin.recording.live import check_target

    return check_target(getattr(args, "live", None))


def open_live(kind: str, args, **settings):
    """The run's live view (twin.recording.live.Live), or None without --live; says where it goes."""
    target = live_target(args)
    if target is None:
        return None
    from twin.recording.live import open_live as open_

    live = open_(kind, target, **settings)
    live_hint(live, getattr(args, "record", None), hasattr(args, "record"))
    return live


def live_hint(live, record=None, records: bool = False) -> None:
    """One line on stderr saying whether a viewer was found or started and where the steps go, or
    that none could start and what the run writes instead (`record`: its --record path; `records`:
    whether the command has --record)."""
    if live is None:
        return
    if live.on:
        print(f"{live.viewer.line()} (the run never waits for it)", file=sys.stderr)
        return
    rest = (f"the run goes on and writes {record}" if record else
            "the run goes on without a live view" + ("; --record PATH.rrd keeps a recording to open later"
                                                     if records else ""))
    print(f"{live.viewer.line()}; {rest}", file=sys.stderr)


# -- hints: commands printed for the user to run next ------------------------------------------------------
# What a hint never carries over from the run that printed it: where its results went.
NOT_CARRIED = ("--json", "--csv", "--export", "--record", "--spawn", "--live", "--help")


def _typed(path: Path) -> str:
    """A path as a user would type it here: relative when it lies below the working directory (links
    kept: a venv's python is one), else absolute."""
    import os

    path = Path(os.path.abspath(path))
    try:
        return str(path.relative_to(Path.cwd()))
    except ValueError:
        return str(path)


def invocation() -> str:
    """The command that started this twin, as it works when typed again in this shell: `twin` when
    that is what PATH finds, else the path of the script that ran (.venv/bin/twin), or the Python
    that ran `-m twin` (also what a caller of twin.cli.main from Python is shown)."""
    import shlex
    import shutil

    script = Path(sys.argv[0]) if sys.argv and sys.argv[0] else None
    if script is not None and script.stem == "twin" and script.is_file():
        found = shutil.which("twin")
        if found and Path(found).resolve() == script.resolve():
            return "twin"
        return shlex.quote(_typed(script))
    exe = Path(sys.executable)
    found = shutil.which(exe.name)
    python = exe.name if found and Path(found).resolve() == exe.resolve() else _typed(exe)
    return f"{shlex.quote(python)} -m twin"


def carried_options(args, command: str, design: bool = True) -> list[str]:
    """The options this run was given that `command` also takes, as command-line words: the model,
    machine, profile, windows and integration, never where results went (NOT_CARRIED). design=False
    leaves the design out too (--design and the --set of a design variable: the next command searches
    it), keeping the machine's --set."""
    from twin.cli import build_parser

    def sub(name):
        return build_parser(name)._subparsers._group_actions[0].choices[name]

    def machine_set(item: str) -> bool:
        name = item.split("=", 1)[0].strip()
        return name in machine_mod.FIELDS or name in machine_mod.ALIASES

    this, target = sub(args.command), set(sub(command)._option_string_actions)
    skip = set(NOT_CARRIED) | (set() if design else {"--design"})
    words: list[str] = []
    for action in this._actions:
        flag = next((o for o in action.option_strings if o.startswith("--")), None)
        if flag is None or flag in skip or flag not in target:
            continue
        value = getattr(args, action.dest, None)
        if value is None or value == action.default:
            continue
        if action.nargs == 0:  # a switch; --gravity and --no-gravity share one dest
            words += [flag] if value == action.const else []
        elif isinstance(value, list):  # repeatable (--set)
            for item in value:
                if design or flag != "--set" or machine_set(item):
                    words += [flag, str(item)]
        elif isinstance(value, tuple):  # a window A:B
            words += [flag, ":".join(f"{v:g}" for v in value)]
        else:
            words += [flag, f"{value:g}" if isinstance(value, float) else str(value)]
    return words


def free_path(stem: str, suffix: str, near: str | None = None) -> str:
    """A path for a hint's output that exists nowhere yet (a hint never replaces a user's file), in a
    folder that does: near's folder, else recordings/ when there is one here, else here."""
    folder = Path(near).parent if near else (Path("recordings") if Path("recordings").is_dir() else Path("."))
    for n in range(1, 1000):
        path = folder / f"{stem}{'' if n == 1 else f'-{n}'}{suffix}"
        if not path.exists():
            return str(path)
    return str(folder / f"{stem}{suffix}")


def command_line(*words: str) -> str:
    """A command as it works when pasted into a shell (each word quoted where it must be)."""
    import shlex

    return " ".join([invocation(), *(shlex.quote(w) for w in words)])
