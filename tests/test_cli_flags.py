"""The CLI/API line: library errors name the parameter to change (`despike=True`), the command line
shows its own option (--despike); argparse stays in twin.cli."""
import ast
import re
from pathlib import Path

import pytest

from twin.cli import COMMANDS, build_parser, main
from twin.cli._flags import flag, render
from twin.core.errors import PARAMETER

SRC = Path(__file__).resolve().parent.parent / "src" / "twin"


def _library_strings():
    """(file, string) of every string literal the library can put in a message: docstrings, twin.cli
    and the recordings' own markdown (rerun text, never an error) left out."""
    for f in sorted(SRC.rglob("*.py")):
        if {"cli", "recording"} & set(f.relative_to(SRC).parts):
            continue
        tree = ast.parse(f.read_text(encoding="utf-8"))
        docstrings = {id(n.body[0].value) for n in ast.walk(tree)
                      if isinstance(n, (ast.Module, ast.ClassDef, ast.FunctionDef, ast.AsyncFunctionDef))
                      and n.body and isinstance(n.body[0], ast.Expr) and isinstance(n.body[0].value, ast.Constant)}
        for node in ast.walk(tree):
            if isinstance(node, ast.Constant) and isinstance(node.value, str) and id(node) not in docstrings:
                yield f.relative_to(SRC), node.value


def _options() -> set[str]:
    out = set()
    for name in COMMANDS:
        sub = build_parser(name)._subparsers._group_actions[0].choices[name]
        out |= {o for a in sub._actions for o in a.option_strings}
    return out


def test_every_parameter_the_library_names_is_an_option_of_the_cli():
    options = _options()
    named = {m.group(1) for _, text in _library_strings() for m in PARAMETER.finditer(text)}
    assert named, "no library message names a parameter: the check checks nothing"
    assert sorted(n for n in named if flag(n) not in options) == []
    from twin.studies.optimize.settings import DE_KNOBS, DEFAULT_STOP, GA_KNOBS, PAPER_STOP

    knobs = (*GA_KNOBS, *DE_KNOBS, *PAPER_STOP, *DEFAULT_STOP)  # named by GASettings as they are given
    assert sorted(k for k in knobs if flag(k) not in options) == []


def test_the_library_uses_no_argparse():
    users = sorted(str(f.relative_to(SRC)) for f in SRC.rglob("*.py") if "cli" not in f.relative_to(SRC).parts
                   and re.search(r"^\s*(import argparse|from argparse)", f.read_text(encoding="utf-8"), re.M))
    assert users == []


@pytest.mark.parametrize("message, shown", [
    ("pass `despike=True` to replace them", "pass --despike to replace them"),
    ("pass `units='g'`", "pass --units g"),
    ("`fs_hz=300` Hz disagrees", "--fs 300 Hz disagrees"),
    ("give `steady=(A, B)` or move `down_at_s`", "give --steady A:B or move --down-at"),
    ("use another `out`, or `overwrite=True`", "use another --out, or --overwrite"),
    ("`transient=(0, 6.5)`", "--transient 0:6.5"),
    ("no parameter here", "no parameter here"),
])
def test_render_shows_options(message, shown):
    assert render(message) == shown


def test_a_library_error_reaches_the_user_as_options(tmp_path, capsys):
    """read_record names despike=True; `twin estimate` says --despike."""
    import numpy as np

    t = np.arange(0, 4, 1 / 300)
    acc = np.column_stack([np.sin(2 * np.pi * 15 * t), 0 * t, 9.81 + np.cos(2 * np.pi * 15 * t)])
    acc[600, 0] += 80.0  # one glitch
    rec = tmp_path / "r.csv"
    rec.write_text("t,ax,ay,az\n" + "\n".join(f"{a:.6f},{b:.6f},{c:.6f},{d:.6f}" for a, (b, c, d) in zip(t, acc)))
    assert main(["estimate", str(rec)]) == 2
    err = capsys.readouterr().err
    assert "pass --despike to replace" in err and "`" not in err
