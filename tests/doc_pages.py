"""Reading the documentation as the docs tests check it: the pages, their fenced code blocks (with
their language), the inline code spans of their prose, and the commands a shell block or a span
holds, split into the program that runs and its arguments.

The convention the pages follow (docs/README.md states it for writers): every fenced block names
its language. `python` blocks run; `bash` blocks hold commands a reader types, each parsed by the
parser of the program it calls (the `twin` command line, a script in scripts/) or named in
EXTERNAL; `console` blocks are transcripts, `$ COMMAND` lines followed by what the command prints
(`...` stands for lines left out), run as written; `text` blocks are output, trees or tables,
never run; `toml`, `xml` and `csv` blocks must parse as such.
"""

from __future__ import annotations

import argparse
import contextlib
import dataclasses
import importlib
import importlib.util
import re
import shlex
import sys
from functools import cache
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
PAGES = [ROOT / "README.md", *sorted((ROOT / "docs").glob("*.md"))]
LANGUAGES = ("python", "bash", "console", "text", "toml", "xml", "csv")

# How a page may call twin, and the programs besides twin and scripts/*.py a page may name (not
# checked here: they are not ours).
TWIN = (("twin",), (".venv/bin/twin",), ("python", "-m", "twin"), ("python3", "-m", "twin"),
        (".venv/bin/python", "-m", "twin"))
PYTHON = ("python", "python3", ".venv/bin/python")
EXTERNAL = (("python3", "-m", "venv"), ("pip",), (".venv/bin/pip",), ("apt-get",), ("dask",), ("rerun",),
            (".venv/bin/rerun",), (".venv/bin/python", "-m", "rerun"), (".venv/bin/python", "-m", "pytest"),
            ("python", "-m", "pytest"), ("source",), ("time",))


@dataclasses.dataclass(frozen=True)
class Block:
    """A fenced code block: the page, the line of its opening fence, its language and its text."""

    page: Path
    line: int
    lang: str
    text: str

    @property
    def where(self) -> str:
        page = self.page.relative_to(ROOT) if self.page.is_relative_to(ROOT) else self.page.name
        return f"{page}:{self.line}"


@dataclasses.dataclass(frozen=True)
class Command:
    """One command of a shell line: the program (a TWIN, PYTHON + script or EXTERNAL prefix, or
    whatever else was typed) and its arguments."""

    kind: str  # "twin", "script", "external" or "unknown"
    program: tuple[str, ...]
    args: tuple[str, ...]

    def __str__(self) -> str:
        return shlex.join(self.program + self.args)


def blocks(page: Path) -> list[Block]:
    """Every fenced block of a page, its indentation (a block inside a list item) removed."""
    out, lines = [], page.read_text(encoding="utf-8").split("\n")
    i = 0
    while i < len(lines):
        m = re.match(r"^(\s*)```(.*)$", lines[i])
        if not m:
            i += 1
            continue
        indent, lang, start, body = len(m.group(1)), m.group(2).strip(), i + 1, []
        i += 1
        while i < len(lines) and not lines[i].lstrip().startswith("```"):
            body.append(lines[i][indent:] if lines[i][:indent].strip() == "" else lines[i].lstrip())
            i += 1
        out.append(Block(page, start, lang, "\n".join(body)))
        i += 1
    return out


def prose_lines(page: Path) -> list[tuple[int, str]]:
    """(line number, text) of every line outside fenced blocks."""
    out, fence = [], False
    for n, line in enumerate(page.read_text(encoding="utf-8").split("\n"), start=1):
        if line.lstrip().startswith("```"):
            fence = not fence
            continue
        if not fence:
            out.append((n, line))
    return out


def spans(page: Path) -> list[tuple[int, str]]:
    """(line number, text) of every inline code span of the prose (single backticks; a span in
    double backticks, which may hold a backtick, as its inner text)."""
    out = []
    for n, line in prose_lines(page):
        for m in re.finditer(r"``\s?(.+?)\s?``|`([^`]+)`", line):
            out.append((n, m.group(1) or m.group(2)))
    return out


def shell_lines(text: str) -> list[str]:
    """The command lines of a shell block: comments dropped, continued lines (a trailing \\) joined."""
    out, pending = [], ""
    for raw in text.split("\n"):
        line = pending + raw
        if line.rstrip().endswith("\\"):
            pending = line.rstrip()[:-1] + " "
            continue
        pending = ""
        if line.strip() and not line.strip().startswith("#"):
            out.append(line.strip())
    return out


def commands(line: str) -> list[Command]:
    """The commands of one shell line (split at &&, ||, ; and |), a trailing comment dropped."""
    words = shlex.split(line, comments=True)
    out, cur = [], []
    for w in [*words, "&&"]:
        if w in ("&&", "||", ";", "|"):
            if cur:
                out.append(classify(tuple(cur)))
            cur = []
        else:
            cur.append(w)
    return out


def classify(words: tuple[str, ...]) -> Command:
    for prefix in TWIN:
        if words[:len(prefix)] == prefix:
            return Command("twin", prefix, words[len(prefix):])
    if words[0] in PYTHON and len(words) > 1 and words[1].startswith("scripts/"):
        return Command("script", words[:2], words[2:])
    if words[0].startswith("scripts/") and words[0].endswith(".py"):
        return Command("script", words[:1], words[1:])
    for prefix in EXTERNAL:
        if words[:len(prefix)] == prefix:
            return Command("external", prefix, words[len(prefix):])
    return Command("unknown", words[:1], words[1:])


def transcript(text: str) -> list[tuple[str, list[str]]]:
    """A console block as (command line, the lines it prints), for each `$ ` line."""
    out: list[tuple[str, list[str]]] = []
    for line in text.split("\n"):
        if line.startswith("$ "):
            out.append((line[2:].strip(), []))
        elif out:
            out[-1][1].append(line.rstrip())
        elif line.strip():
            raise ValueError(f"output before the first `$ ` line: {line!r}")
    for _, printed in out:
        while printed and not printed[-1]:
            printed.pop()
    return out


class _Parsed(Exception):
    pass


@cache
def script_parser(name: str) -> argparse.ArgumentParser:
    """A script's own argument parser, as its main() builds it (main stops at its parse_args)."""
    path = ROOT / name
    if not path.is_file():
        raise FileNotFoundError(f"no script {name}")
    spec = importlib.util.spec_from_file_location(f"docs_script_{path.stem}", path)
    module = importlib.util.module_from_spec(spec)
    sys.modules[spec.name] = module
    saved_path, saved_argv, parse = list(sys.path), sys.argv, argparse.ArgumentParser.parse_args
    caught = []

    def stop(self, args=None, namespace=None):
        caught.append(self)
        raise _Parsed

    try:
        spec.loader.exec_module(module)
        argparse.ArgumentParser.parse_args = stop
        sys.argv = [str(path)]
        with contextlib.suppress(_Parsed):
            module.main()
    finally:
        argparse.ArgumentParser.parse_args = parse
        sys.path[:], sys.argv = saved_path, saved_argv
    assert caught, f"{name}: main() parsed no arguments"
    return caught[0]




# -- names a page or a comment gives ------------------------------------------------------------------
MODULE_PATH = re.compile(r"(?<![\w./-])twin(?:\.[A-Za-z_]\w*)+")
FROM_IMPORT = re.compile(r"\bfrom (twin(?:\.\w+)*) import ((?:\w+(?:, )?)+)")
FILE_SUFFIXES = ("rrd", "json", "csv", "xml", "toml", "md", "py", "png", "parquet", "txt")


@cache
def _models():
    from twin.model.twin_model import load_model

    return tuple(load_model(n) for n in ("washer2d", "washer2d_semiactive", "washer3d_floor"))


def _attr_chain(obj, parts) -> str | None:
    for i, attr in enumerate(parts):
        if dataclasses.is_dataclass(obj) and isinstance(obj, type) and attr in {f.name for f in dataclasses.fields(obj)}:
            return None  # a field of a dataclass: its value is not the class's to give
        if not hasattr(obj, attr):
            return f"no {attr!r}"
        obj = getattr(obj, attr)
    return None


def resolve(name: str) -> str | None:
    """None if a dotted twin name exists: a module path (twin.a.b, then attributes of the deepest
    module it names), or, since `twin` is also the usual name of a TwinModel, attributes of a
    shipped TwinModel (twin.contract.tub). Else what is missing."""
    parts = name.split(".")
    if parts[-1] in FILE_SUFFIXES:
        return None  # a file name such as twin.json
    for i in range(len(parts), 0, -1):
        try:
            module = importlib.import_module(".".join(parts[:i]))
            break
        except ModuleNotFoundError:
            continue
    problem = _attr_chain(module, parts[i:])
    if problem is None:
        return None
    if any(_attr_chain(m, parts[1:]) is None for m in _models()):
        return None
    return f"{name}: {problem} in {'.'.join(parts[:i])}"


def name_problems(text: str) -> list[str]:
    """Every dotted twin name and `from twin.x import a, b` of a text that does not exist."""
    out = [p for m in MODULE_PATH.findall(text) if (p := resolve(m))]
    for module, names in FROM_IMPORT.findall(text):
        out += [f"from {module} import {n}: {p}" for n in names.split(", ") if (p := resolve(f"{module}.{n}"))]
    return out
