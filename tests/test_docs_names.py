"""Every name the documentation gives exists: the module paths and `from twin... import` names of
README.md and docs/ (and of the comments and docstrings of src/ and scripts/), the repository files
they name, and the flags they say a command takes; every shipped model is listed where the pages
list them; the command line's help names no commit. A stale name fails here, not a reader."""

from __future__ import annotations

import ast
import io
import os
import re
import tokenize
from functools import cache
from pathlib import Path

import pytest

from doc_pages import PAGES, ROOT, blocks, name_problems, prose_lines, script_parser, spans

ROOTED = ("src", "tests", "scripts", "models", "docs", ".ci")  # recordings/ holds what the commands write
PATH = re.compile(r"(?<![\w./-])((?:" + "|".join(re.escape(r) for r in ROOTED) + r")/[\w./-]*)")
BARE_PY = re.compile(r"(?<![\w./-])((?:\w+/)*\w+\.py)\b")
# Options of the programs the pages call besides twin and scripts/ (pip, Dask, rerun).
EXTERNAL_FLAGS = {"--no-cache-dir", "--nworkers", "--nthreads", "--scheduler-file", "--port", "--serve-web", "--save"}


def page_texts(page: Path) -> list[tuple[int, str]]:
    """(line, text) of what a page says: its prose and its blocks, except python blocks, which run
    (tests/test_docs_code.py) and whose `twin` is a variable."""
    return prose_lines(page) + [(b.line, b.text) for b in blocks(page) if b.lang != "python"]


@cache
def repo_files() -> list[str]:
    """The repository's files (what a clone holds, less what the commands write)."""
    skip = {".venv", ".git", "__pycache__", "recordings", "node_modules", ".pytest_cache"}
    out = []
    for folder, dirs, names in os.walk(ROOT):
        dirs[:] = [d for d in dirs if d not in skip and not d.endswith(".egg-info")]
        out += [str((Path(folder) / n).relative_to(ROOT)) for n in names]
    return out


def path_problems(text: str, files: list[str]) -> list[str]:
    """Repository paths a text names that do not exist: rooted ones (docs/x.md, src/twin/...) exactly
    (one followed by a placeholder, docs/viewer_<name>.png, as a prefix), other .py names as the end
    of some file's path (engine/base.py, checks.py)."""
    out = []
    for m in PATH.finditer(text):
        path = m.group(1).rstrip(".,;:")
        rest = text[m.end():m.end() + 1]
        if rest in ("<", "*", "{") or path.endswith(("_", "-")):
            ok = any(f.startswith(path) for f in files)
        else:
            ok = (ROOT / path).exists()
        if not ok:
            out.append(f"no file {path}")
    rooted = {m.group(1) for m in PATH.finditer(text)}
    for m in BARE_PY.finditer(text):
        name = m.group(1)
        if any(r.endswith(name) for r in rooted) or name.split("/")[0] in ROOTED:
            continue
        if not any(f == name or f.endswith("/" + name) for f in files):
            out.append(f"no file ending {name}")
    return out


@cache
def twin_options() -> dict[str, set[str]]:
    """Each twin subcommand's options."""
    from twin.cli import COMMANDS, build_parser

    out = {}
    for name in COMMANDS:
        sub = build_parser(name)._subparsers._group_actions[0].choices[name]
        out[name] = set(sub._option_string_actions)
    return out


@cache
def script_options() -> set[str]:
    out = set()
    for path in sorted((ROOT / "scripts").glob("*.py")):
        out |= set(script_parser(str(path.relative_to(ROOT)))._option_string_actions)
    return out


SEP = r"(?:,\s*|,?\s+and\s+|,?\s+or\s+)"
# `--flag ...` (a, b and c), and `--flag` on `twin a`, `twin b` and `twin c`
CLAIMS = (re.compile(r"`(--[\w-]+)[^`]*`\s*\(((?:[a-z]+" + SEP + r")*[a-z]+)\)"),
          re.compile(r"`(--[\w-]+)[^`]*`\s+on\s+((?:`twin [a-z]+`" + SEP + r")*`twin [a-z]+`)"))


def flag_problems(prose: str, known: set[str], per_command: dict[str, set[str]]) -> list[str]:
    """A flag in a code span of its own must be an option of some twin subcommand, script or known
    program; `--flag ...` (a, b and c) must be an option of each subcommand listed."""
    out = []
    for span in re.findall(r"`([^`]+)`", prose):
        if span.startswith("--"):
            for flag in re.findall(r"(?<![\w-])--[\w-]+", span.split()[0]):
                if flag not in known:
                    out.append(f"`{span}`: no command takes {flag}")
    for flag, listed in [c for rx in CLAIMS for c in rx.findall(prose)]:
        names = [n.strip("`").removeprefix("twin ") for n in re.split(SEP, listed)]
        if all(n in per_command for n in names):
            out += [f"`{flag}` ({listed.strip()}): twin {n} has no {flag}" for n in names if flag not in per_command[n]]
    return out


def known_flags() -> set[str]:
    return set().union(*twin_options().values()) | script_options() | EXTERNAL_FLAGS


# -- the pages -------------------------------------------------------------------------------------------
@pytest.mark.parametrize("page", PAGES, ids=lambda p: str(p.relative_to(ROOT)))
def test_every_module_path_exists(page):
    assert [f"{n}: {p}" for n, text in page_texts(page) for p in name_problems(text)] == []


@pytest.mark.parametrize("page", PAGES, ids=lambda p: str(p.relative_to(ROOT)))
def test_every_file_named_exists(page):
    files = repo_files()
    assert [f"{n}: {p}" for n, text in page_texts(page) for p in path_problems(text, files)] == []


@pytest.mark.parametrize("page", PAGES, ids=lambda p: str(p.relative_to(ROOT)))
def test_every_flag_named_exists(page):
    prose = "\n".join(line for _, line in prose_lines(page))
    assert flag_problems(prose, known_flags(), twin_options()) == []


COMMAND = re.compile(r"scripts/\w+\.py|`twin [a-z]+|^\$ twin |^\s*(?:\.venv/bin/)?twin [a-z]+", re.M)
QUOTES = {"paper.md"}  # the reference paper's own tables, quoted, not computed


def uncommanded_tables(page: Path) -> list[str]:
    """Result tables (three or more decimal numbers) with no command in their section (from its
    heading to just after the table): each published table says which command made it."""
    lines = page.read_text(encoding="utf-8").split("\n")
    out, section, fence, i = [], 0, False, 0
    while i < len(lines):
        if lines[i].lstrip().startswith("```"):
            fence = not fence
        elif not fence and lines[i].startswith("#"):
            section = i
        elif not fence and lines[i].startswith("|") and i + 1 < len(lines) and re.fullmatch(r"\|[-:| ]+\|", lines[i + 1]):
            j = i
            while j < len(lines) and lines[j].startswith("|"):
                j += 1
            if len(re.findall(r"\d\.\d", "\n".join(lines[i:j]))) >= 3 and not COMMAND.search("\n".join(lines[section:j + 3])):
                out.append(f"{page.name}:{i + 1}: {lines[i][:60]}")
            i = j
            continue
        i += 1
    return out


@pytest.mark.parametrize("page", [p for p in PAGES if p.name not in QUOTES], ids=lambda p: str(p.relative_to(ROOT)))
def test_every_result_table_names_its_command(page):
    assert uncommanded_tables(page) == []


def test_every_shipped_model_is_listed():
    """usage.md's --model list and models.md name every model in models/."""
    shipped = sorted(p.stem for p in (ROOT / "models").glob("*.xml"))
    for page in ("docs/usage.md", "docs/models.md"):
        named = {s for _, s in spans(ROOT / page)} | set(re.findall(r"models/(\w+)\.xml", (ROOT / page).read_text()))
        assert [m for m in shipped if m not in named] == [], page


# -- the code's comments and docstrings, and the help ------------------------------------------------------
def comments_and_docstrings(source: str) -> list[tuple[int, str]]:
    out = [(t.start[0], t.string) for t in tokenize.generate_tokens(io.StringIO(source).readline)
           if t.type == tokenize.COMMENT]
    for node in ast.walk(ast.parse(source)):
        if isinstance(node, (ast.Module, ast.ClassDef, ast.FunctionDef, ast.AsyncFunctionDef)):
            doc = ast.get_docstring(node, clean=False)
            if doc:
                out.append((node.body[0].lineno, doc))
    return out


CODE = sorted((ROOT / "src").rglob("*.py")) + sorted((ROOT / "scripts").glob("*.py")) + sorted((ROOT / "models").glob("*.toml"))


@pytest.mark.parametrize("path", CODE, ids=lambda p: str(p.relative_to(ROOT)))
def test_the_code_names_only_module_paths_that_exist(path):
    source = path.read_text(encoding="utf-8")
    notes = (comments_and_docstrings(source) if path.suffix == ".py" else
             [(n, line) for n, line in enumerate(source.splitlines(), start=1) if line.lstrip().startswith("#")])
    assert [f"{n}: {p}" for n, text in notes for p in name_problems(text)] == []


def test_the_help_names_no_commit():
    from twin.cli import COMMANDS, build_parser

    for name in COMMANDS:
        text = build_parser(name)._subparsers._group_actions[0].choices[name].format_help()
        assert not re.search(r"\bcommit\s+[0-9a-f]{7,}", text), name


# -- the checks fail where they should ---------------------------------------------------------------------
def test_the_checks_catch_stale_names():
    text = ("`twin.backend.DaskBackend`, twin.sweep.run_sweep, `from twin import load_model, sweep`, "
            "twin.evaluation.backend.DaskBackend, twin.contract.tub, twin.design.UNITS, twin.json")
    assert name_problems(text) == ["twin.backend.DaskBackend: no 'backend' in twin",
                                   "twin.sweep.run_sweep: no 'sweep' in twin",
                                   "twin.design.UNITS: no 'design' in twin",
                                   "from twin import sweep: twin.sweep: no 'sweep' in twin"]
    files = repo_files()
    text = ("src/twin/contract.py, src/twin/model/contract.py, docs/viewer_<name>.png, docs/nothing_<x>.png, "
            "engine/base.py, engine/gone.py, recordings/out.rrd, models/washer2d.xml.")
    assert path_problems(text, files) == ["no file src/twin/contract.py", "no file docs/nothing_",
                                          "no file ending engine/gone.py"]
    per = {"simulate": {"--record", "--spawn"}, "estimate": {"--record"}}
    prose = ("`--record PATH.rrd` (simulate and estimate) writes; `--spawn` (simulate,\nestimate) opens; "
             "`--nothing` here; `--spawn` (the viewer) is prose; `--spawn` on `twin simulate` and `twin estimate`.")
    assert flag_problems(prose, {"--record", "--spawn"}, per) == [
        "`--nothing`: no command takes --nothing", "`--spawn` (simulate,\nestimate): twin estimate has no --spawn",
        "`--spawn` (`twin simulate` and `twin estimate`): twin estimate has no --spawn"]


def test_a_table_without_its_command_is_found(tmp_path):
    page = tmp_path / "p.md"
    page.write_text("# A\n\n| a | b |\n|---|---|\n| 1.5 | 2.5 |\n| 3.5 | 4 |\n\n# B\n\n`python scripts/x.py`:\n\n"
                    "| a |\n|---|\n| 1.5 2.5 3.5 |\n")
    assert uncommanded_tables(page) == ["p.md:3: | a | b |"]


def test_a_planted_stale_path_fails_the_page_tests(tmp_path, monkeypatch):
    """The page tests themselves, on a copy of a page with one stale name planted in each kind."""
    page = tmp_path / "usage.md"
    page.write_text((ROOT / "docs" / "usage.md").read_text(encoding="utf-8")
                    + "\nSee `twin.engine.plan`, `src/twin/optimize.py` and `--spawn` (estimate).\n")
    with pytest.raises(AssertionError, match="twin.engine.plan"):
        test_every_module_path_exists(page)
    with pytest.raises(AssertionError, match="src/twin/optimize.py"):
        test_every_file_named_exists(page)
    with pytest.raises(AssertionError, match="twin estimate has no --spawn"):
        test_every_flag_named_exists(page)
