"""Start-up: the command line imports only what the command asked for runs on."""

import json
import pkgutil
import subprocess
import sys

import twin.cli
from twin.cli import COMMANDS, build_parser

HEAVY = ("mujoco", "scipy", "pygad", "dask", "distributed", "rerun", "pyarrow", "matplotlib")


def imported_after(code: str) -> list[str]:
    """The heavy packages in sys.modules after running code in a fresh interpreter."""
    probe = f"{code}\nimport json, sys\nprint(json.dumps(sorted({{m.split('.')[0] for m in sys.modules}})))"
    out = subprocess.run([sys.executable, "-c", probe], capture_output=True, text=True, check=True).stdout
    return [m for m in json.loads(out.strip().splitlines()[-1]) if m in HEAVY]


def test_importing_twin_and_its_command_line_imports_no_engine():
    assert imported_after("import twin.cli") == []
    assert imported_after("import twin; twin.Design; twin.Machine") == []
    modules = "; ".join(f"import twin.cli.{name}" for name in COMMANDS)
    assert imported_after(modules) == []


def test_help_imports_no_engine_and_simulate_help_only_its_own():
    run = "import sys\nfrom twin.cli import main\ntry:\n    main([{}])\nexcept SystemExit:\n    pass"
    assert imported_after(run.format("'--help'")) == []
    assert imported_after(run.format("'simulate', '--help'")) == []


def test_every_subcommand_is_listed_and_builds():
    found = {m.name for m in pkgutil.iter_modules(twin.cli.__path__) if not m.name.startswith("_")} - {"common"}
    assert found == set(COMMANDS)
    parser = build_parser()
    sub = next(a for a in parser._actions if a.dest == "command")
    assert list(sub.choices) == list(COMMANDS)
    assert all(h.help == COMMANDS[h.dest] for h in sub._choices_actions)
