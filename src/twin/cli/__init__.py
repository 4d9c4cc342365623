"""The `twin` command line: one subcommand per module in this package (each a thin layer over the API).

A subcommand module defines add_parser(subparsers) and run(args) -> int, and is listed in COMMANDS
with its one-line help, so that `twin --help` imports no subcommand and `twin CMD` imports only
CMD's module (each imports what its run needs inside it: start-up stays fast). A module found here
but not listed still works: it is imported at start-up and placed by its ORDER.
Errors caused by the user (TwinError) print one line and exit with status 2; the library
parameters they name are shown as this command line's options (twin.cli._flags).
"""

from __future__ import annotations

import argparse
import importlib
import pkgutil
import sys

from twin.cli._flags import render
from twin.core.errors import DivergedError, TwinError

# name -> one-line help, in --help's order; the module is twin.cli.<name>.
COMMANDS = {
    "inspect": "check a model file against the contract and describe it",
    "simulate": "simulate one design and print the paper's vibration measures",
    "optimize": "optimise the suspension: a tuned GA (default), the paper's GA, NSGA-II or differential evolution",
    "sweep": "evaluate many designs (CSV, paper grid, TOML grid, Latin hypercube); resumable",
    "envelope": "the safe spin-speed envelope: margin and excursion over unbalance x rpm",
    "calibrate": "fit the machine (mass, unbalance, angle, tau) to the rig or a measurement",
    "sensitivity": "one-at-a-time sensitivity of f1, f2, f3 and the stepping margin",
    "modes": "natural frequencies, mode shapes, damping and critical spin speeds",
    "synth": "write a synthetic accelerometer record of the twin and its ground truth",
    "estimate": "estimate displacement and spin speed from an accelerometer record",
    "validate": "compare the twin with an accelerometer record (the paper's Table 2)",
    "fmu": "write one design as a co-simulation FMU (FMI 2.0) for Simulink, Modelica or any FMI master",
    "unbalance": "estimate the unbalance and the load's inertia from a drive record (speed and torque)",
    "cycle": "run the spin cycle's controller on the twin: plateau, estimate, decision, spin, for one load or many",
}


class Parser(argparse.ArgumentParser):
    """argparse with one-line errors (no usage dump), exit status 2."""

    def error(self, message):
        self.exit(2, f"{self.prog}: error: {message}\n")


def _unlisted():
    """Subcommand modules of this package that COMMANDS does not list (imported, by ORDER)."""
    mods = []
    for info in pkgutil.iter_modules(__path__):
        if info.name.startswith("_") or info.name == "common" or info.name in COMMANDS:
            continue
        mod = importlib.import_module(f"{__name__}.{info.name}")
        if hasattr(mod, "add_parser"):
            mods.append(mod)
    return sorted(mods, key=lambda m: (getattr(m, "ORDER", 100), m.__name__))


class _Help(argparse._SubParsersAction):
    """Subparsers whose add_parser takes the one-line help from COMMANDS."""

    def add_parser(self, name, **kwargs):
        if name in COMMANDS:
            kwargs.setdefault("help", COMMANDS[name])
        return super().add_parser(name, **kwargs)


def build_parser(command: str | None = None) -> Parser:
    """The parser; with a command, only that subcommand's module is imported (the others are listed)."""
    parser = Parser(prog="twin", description="Digital twin of a horizontal-axis washing machine suspension.")
    parser.register("action", "parsers", _Help)
    sub = parser.add_subparsers(dest="command", required=True, metavar="COMMAND", parser_class=Parser)
    for name in COMMANDS:
        if command is None or name == command:
            importlib.import_module(f"{__name__}.{name}").add_parser(sub)
        else:
            sub.add_parser(name, add_help=False)
    for mod in _unlisted():
        mod.add_parser(sub)
    return parser


def _command(argv: list[str]) -> str | None:
    """The subcommand asked for: the first word that is not an option (None: none, or not known)."""
    word = next((a for a in argv if not a.startswith("-")), None)
    return word if word in COMMANDS else None


def main(argv: list[str] | None = None) -> int:
    argv = sys.argv[1:] if argv is None else list(argv)
    command = _command(argv)
    parser = build_parser(command) if command else _listing()
    args = parser.parse_args(argv)
    from twin.core.output import results_on_stdout

    try:
        with results_on_stdout():  # a result written to "-" claims stdout; the printed report moves to stderr
            return int(args.run(args) or 0)
    except DivergedError as e:
        print(f"twin {args.command}: diverged: {render(str(e))}", file=sys.stderr)
        return 3
    except TwinError as e:
        print(f"twin {args.command}: error: {render(str(e))}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        print(f"twin {args.command}: interrupted", file=sys.stderr)
        return 130
    except BrokenPipeError:  # the reader of a result on standard output went away (`| head`): stop quietly
        _silence_stdout()
        return 141


def _silence_stdout() -> None:
    """Point the closed standard output at the null device, so that the interpreter's last flush
    at exit does not fail again (the recipe of Python's signal module documentation)."""
    import os

    try:
        os.dup2(os.open(os.devnull, os.O_WRONLY), sys.__stdout__.fileno())
    except (OSError, AttributeError, ValueError):
        pass


def _listing() -> Parser:
    """The parser for `twin`, `twin --help` or an unknown command: every subcommand listed, none imported."""
    return build_parser(command="")


if __name__ == "__main__":
    sys.exit(main())
