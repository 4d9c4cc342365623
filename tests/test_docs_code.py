"""Every code block of README.md and docs/ works as a reader would use it (the convention is in
tests/doc_pages.py and docs/README.md): python blocks run; console transcripts run and print what
they show; every command of a bash block is parsed by the parser of the program it calls, so a
subcommand or flag that no longer exists fails here; toml, xml and csv blocks parse. An inline
code span that calls `twin SUBCOMMAND --flag ...` names a subcommand and flags that exist."""

from __future__ import annotations

import argparse
import contextlib
import csv
import io
import os
import re
import shlex
import sys
import tomllib
import xml.etree.ElementTree as ET
from functools import cache
from pathlib import Path

import pytest

import doc_pages
from doc_pages import (PAGES, ROOT, Block, Command, blocks, classify, commands, script_parser, shell_lines, spans,
                       transcript)

ALL = [b for page in PAGES for b in blocks(page)]


def of(*langs: str) -> list[Block]:
    return [b for b in ALL if b.lang in langs]


# -- parsing a command as its program would ------------------------------------------------------------
@cache
def twin_parser(command: str | None):
    from twin.cli import _listing, build_parser

    return build_parser(command) if command else _listing()


def subparser(command: str) -> argparse.ArgumentParser:
    return twin_parser(command)._subparsers._group_actions[0].choices[command]


def options(parser: argparse.ArgumentParser) -> set[str]:
    return set(parser._option_string_actions)


def flags(args) -> list[str]:
    """The options a command line names (`--x=v` as `--x`)."""
    return [a.split("=", 1)[0] for a in args if a.startswith("--")]


def parse_problem(parser: argparse.ArgumentParser, args) -> str | None:
    """What the parser says of these arguments (None: they parse), and any option named by an
    abbreviation argparse would accept but a reader should not rely on."""
    err = io.StringIO()
    with contextlib.redirect_stderr(err), contextlib.redirect_stdout(io.StringIO()):
        try:
            parser.parse_args(list(args))
        except SystemExit as e:
            if e.code not in (0, None):
                return err.getvalue().strip().splitlines()[-1] if err.getvalue().strip() else f"exit {e.code}"
    known = options(parser)
    for sub in parser._subparsers._group_actions if parser._subparsers else ():
        for choice in sub.choices.values():
            known |= options(choice)
    unknown = [f for f in flags(args) if f not in known]
    return f"not an option (abbreviated?): {', '.join(unknown)}" if unknown else None


def twin_problem(args) -> str | None:
    from twin.cli import COMMANDS

    command = next((a for a in args if not a.startswith("-")), None)
    return parse_problem(twin_parser(command if command in COMMANDS else None), args)


def command_problem(cmd: Command) -> str | None:
    if cmd.kind == "twin":
        return twin_problem(cmd.args)
    if cmd.kind == "script":
        script = cmd.program[-1]
        try:
            return parse_problem(script_parser(script), cmd.args)
        except FileNotFoundError as e:
            return str(e)
    if cmd.kind == "unknown":
        return (f"{cmd.program[0]!r} is neither twin, a script nor a known program (tests/doc_pages.py "
                "EXTERNAL); give the block another language if it is not commands")
    return None


def shell_problems(block: Block) -> list[str]:
    out = []
    for line in shell_lines(block.text):
        try:
            cmds = commands(line)
        except ValueError as e:
            out.append(f"{block.where}: {line!r}: {e}")
            continue
        out += [f"{block.where}: `{c}`: {p}" for c in cmds if (p := command_problem(c))]
    return out


# -- the blocks ----------------------------------------------------------------------------------------
def test_every_block_names_its_language():
    unnamed = [f"{b.where}: ```{b.lang}" for b in ALL if b.lang not in doc_pages.LANGUAGES]
    assert unnamed == [], f"name one of {', '.join(doc_pages.LANGUAGES)} after the opening fence"


@pytest.mark.parametrize("block", of("bash"), ids=lambda b: b.where)
def test_every_shell_command_parses(block):
    assert shell_problems(block) == []


@pytest.mark.parametrize("block", of("python"), ids=lambda b: b.where)
def test_every_python_block_runs(block, tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)  # what a block writes lands here
    exec(compile(block.text, block.where, "exec"), {"__name__": "__docs__"})


def run_twin(line: str) -> tuple[int, str]:
    """A `$ ` line of twin commands run in this process: the exit status of the last one run (&&
    stops at the first that fails) and what they printed, stdout and stderr together."""
    from twin.cli import main

    out, rc = io.StringIO(), 0
    for cmd in commands(line):
        assert cmd.kind == "twin", f"`{cmd}`: a transcript runs twin commands only"
        with contextlib.redirect_stdout(out), contextlib.redirect_stderr(out):
            try:
                rc = main(list(cmd.args))
            except SystemExit as e:
                rc = e.code
        if rc != 0:
            break
    return rc, out.getvalue()


def shown_problem(shown: list[str], printed: str) -> str | None:
    """None if the printed lines hold the shown ones in order, each whole (`...` skips any lines)."""
    got = [line.rstrip() for line in printed.split("\n")]
    i = 0
    for want in shown:
        if want.strip() == "...":
            continue
        while i < len(got) and got[i] != want:
            i += 1
        if i == len(got):
            return f"it printed no line {want!r} (in order)"
        i += 1
    return None


@pytest.mark.parametrize("page", sorted({b.page for b in of("console")}), ids=lambda p: str(p.relative_to(ROOT)))
def test_every_transcript_prints_what_it_shows(page, tmp_path, monkeypatch):
    """A page's transcripts in order, in one folder, as a reader would type them (a later one may
    read what an earlier one wrote)."""
    monkeypatch.chdir(tmp_path)
    for block in (b for b in of("console") if b.page == page):
        for line, shown in transcript(block.text):
            rc, printed = run_twin(line)
            problem = shown_problem(shown, printed)
            assert problem is None, f"{block.where}: `{line}` (exit {rc}): {problem}; it printed:\n{printed}"
            errors = any(re.search(r": error: ", s) for s in shown)
            assert (rc == 2) if errors else rc == 0, f"{block.where}: `{line}` exited {rc}:\n{printed}"


@pytest.mark.parametrize("block", of("toml", "xml", "csv"), ids=lambda b: b.where)
def test_every_data_block_parses(block):
    if block.lang == "toml":
        tomllib.loads(block.text)
    elif block.lang == "xml":
        ET.fromstring(block.text)
    else:
        rows = list(csv.reader(io.StringIO(block.text.strip())))
        assert len({len(r) for r in rows}) == 1, f"{block.where}: rows of different lengths"


# -- inline spans that call twin ---------------------------------------------------------------------------
def span_problem(text: str) -> str | None:
    """For a span `twin SUBCOMMAND [--flag ...]`: the subcommand and each flag exist (the span may
    leave values out: it names options in prose)."""
    from twin.cli import COMMANDS

    try:
        words = shlex.split(text)
    except ValueError:
        return None
    cmd = classify(tuple(words))
    if cmd.kind != "twin" or not cmd.args:
        return None
    head = cmd.args[0]
    if head.startswith("-"):
        return twin_problem(cmd.args) if head == "--help" else None
    if not re.fullmatch(r"[a-z][a-z0-9_-]*", head):  # prose such as `twin (true)` or `twin sweep: error: ...`
        return None
    if head not in COMMANDS:
        return f"no subcommand {head!r}"
    unknown = [f for f in flags(cmd.args) if f not in options(subparser(head))]
    return f"twin {head} has no {', '.join(unknown)}" if unknown else None


def test_every_twin_span_names_what_exists():
    found = [f"{p.relative_to(ROOT)}:{n}: `{s}`: {problem}" for p in PAGES for n, s in spans(p)
             if (problem := span_problem(s))]
    assert found == []


# -- the checks fail where they should ---------------------------------------------------------------------
def test_the_checks_catch_a_stale_command(tmp_path):
    page = tmp_path / "p.md"
    page.write_text("Run `twin optimise --fast` or `twin simulate --spwan`.\n\n```bash\n"
                    "twin simulate --design paper-f3 --spwan\ntwin simulate --dt\n"
                    "twin simulate --record run.rrd --spawn   # fine\n"
                    ".venv/bin/python scripts/semiactive_study.py --quick --fast\n"
                    ".venv/bin/python scripts/gone.py\nmake all\n```\n\n```\nno language\n```\n")
    (bash, plain) = blocks(page)
    problems = shell_problems(bash)
    assert len(problems) == 5, problems
    assert "--spwan" in problems[0] and "--dt" in problems[1] and "--fast" in problems[2]
    assert "no script scripts/gone.py" in problems[3] and "'make'" in problems[4]
    assert plain.lang not in doc_pages.LANGUAGES
    assert [span_problem(s) for _, s in spans(page)] == ["no subcommand 'optimise'", "twin simulate has no --spwan"]
    assert span_problem("twin sweep: error: designs CSV") is None and span_problem("twin (true)") is None


def test_the_transcript_check_catches_other_output():
    assert shown_problem(["a", "...", "c"], "a\nb\nc\n") is None
    assert shown_problem(["a", "c"], "c\na\n") == "it printed no line 'c' (in order)"
    assert shown_problem(["  f3 (1/m)   91.48"], "  f3 (1/m)   91.49\n") is not None
    assert transcript("$ twin a\nout\n\n$ twin b\n") == [("twin a", ["out"]), ("twin b", [])]
