"""The documentation holds together: README.md and docs/*.md link only to files and headings that
exist, name only scripts that exist, the README stays a short front door, and it shows the test
command that CI (.ci/run) runs."""
import re
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parent.parent
PAGES = [ROOT / "README.md", *sorted((ROOT / "docs").glob("*.md"))]
README_MAX_LINES = 250

LINK = re.compile(r"!?\[[^\]]*\]\(([^)\s]+)(?:\s+\"[^\"]*\")?\)")
HEADING = re.compile(r"^(#{1,6})\s+(.+?)\s*#*\s*$")
SCRIPT = re.compile(r"scripts/[\w./-]*?\.py\b")


def prose(text: str) -> str:
    """The text with fenced code blocks and inline code spans blanked (links there are not links)."""
    out, fence = [], False
    for line in text.split("\n"):
        if line.lstrip().startswith("```"):
            fence = not fence
            out.append("")
            continue
        out.append("" if fence else re.sub(r"`[^`]*`", "``", line))
    return "\n".join(out)


def slug(heading: str) -> str:
    """GitHub's anchor for a heading: lower case, punctuation dropped, spaces to hyphens."""
    text = heading.strip().lower().replace("`", "")
    text = re.sub(r"[^\w\- ]", "", text)
    return text.replace(" ", "-")


def anchors(path: Path) -> set[str]:
    """Every heading anchor of a markdown file, with GitHub's -1, -2 suffixes for repeats."""
    seen: dict[str, int] = {}
    out = set()
    fence = False
    for line in path.read_text(encoding="utf-8").split("\n"):
        if line.lstrip().startswith("```"):
            fence = not fence
            continue
        m = None if fence else HEADING.match(line)
        if m:
            base = slug(m.group(2))
            n = seen.get(base, 0)
            seen[base] = n + 1
            out.add(base if n == 0 else f"{base}-{n}")
    return out


def link_problems(page: Path, root: Path = ROOT) -> list[str]:
    problems = []
    for target in LINK.findall(prose(page.read_text(encoding="utf-8"))):
        if re.match(r"[a-z][a-z0-9+.-]*:", target):  # http:, https:, mailto:
            continue
        path_part, _, anchor = target.partition("#")
        dest = (page.parent / path_part).resolve() if path_part else page
        if not dest.exists():
            problems.append(f"{page.name}: link to {target}: no file {dest.relative_to(root)}")
        elif anchor and dest.suffix == ".md" and anchor not in anchors(dest):
            problems.append(f"{page.name}: link to {target}: no heading #{anchor} in {dest.relative_to(root)}")
    return problems


def test_the_pages_exist():
    names = {p.name for p in PAGES}
    assert {"README.md", "contract.md", "usage.md", "measurement.md", "recordings.md", "choices.md"} <= names


@pytest.mark.parametrize("page", PAGES, ids=lambda p: str(p.relative_to(ROOT)))
def test_every_relative_link_and_image_resolves(page):
    assert link_problems(page) == []


@pytest.mark.parametrize("page", PAGES, ids=lambda p: str(p.relative_to(ROOT)))
def test_every_script_named_exists(page):
    named = set(SCRIPT.findall(page.read_text(encoding="utf-8")))
    assert sorted(s for s in named if not (ROOT / s).is_file()) == []


def test_readme_is_short():
    n = len((ROOT / "README.md").read_text(encoding="utf-8").splitlines())
    assert n <= README_MAX_LINES, f"README.md has {n} lines; move detail into docs/"


def test_readme_shows_the_command_ci_runs():
    """.ci/run runs the README's test command verbatim."""
    ci = [line.strip() for line in (ROOT / ".ci" / "run").read_text().splitlines()
          if line.startswith("python3 -m venv")]
    assert len(ci) == 1, ".ci/run no longer has one 'python3 -m venv ...' command line"
    command = ci[0]
    lines = [line.strip() for line in (ROOT / "README.md").read_text(encoding="utf-8").splitlines()]
    assert command in lines, f"README.md has no line '{command}'"


def test_the_checks_catch_what_they_check(tmp_path):
    """The link, anchor and slug rules on a page made to break them."""
    (tmp_path / "a.md").write_text("# A page: its `title`\n\n## Twice\n\n## Twice\n")
    page = tmp_path / "b.md"
    page.write_text("[ok](a.md#a-page-its-title) [ok](a.md#twice-1) [self](#here)\n# Here\n"
                    "[gone](missing.md) [bad](a.md#nowhere) ![img](no.png)\n"
                    "`[code](not-a-link.md)`\n```\n[fenced](not-a-link.md)\n```\n[web](https://example.org)\n")
    problems = link_problems(page, root=tmp_path)
    assert len(problems) == 3, problems
    assert any("missing.md" in p for p in problems)
    assert any("#nowhere" in p for p in problems)
    assert any("no.png" in p for p in problems)


# -- the repository stands on its own ------------------------------------------------------------------
# The paper's facts live in docs/paper.md; nothing may point at files outside the repository (the
# project's working notes) or at numbered issues, which a reader cannot open.
OUTSIDE = re.compile(r"PAPER\.md|DOMAIN\.md|API_NOTES|\.\./shared|\b[Ii]ssues? #?\d+")
# Searched whole: every text file under these (this file aside: it names what it looks for).
WHOLE = ["README.md", "docs", "scripts", "models", "src", "tests"]


def outside_references(text: str) -> list[str]:
    return [m.group(0) for m in OUTSIDE.finditer(text)]


def _files(name: str):
    p = ROOT / name
    files = [p] if p.is_file() else sorted(f for f in p.rglob("*") if f.is_file())
    return [f for f in files if f.suffix in {".md", ".py", ".xml", ".json", ".toml", ".txt", ".csv"}
            and f != Path(__file__).resolve() and "__pycache__" not in f.parts]


def printable_strings(source: str) -> list[tuple[int, str]]:
    """(line, text) of every string literal of a Python module except its docstrings."""
    import ast

    tree = ast.parse(source)
    docstrings = set()
    for node in ast.walk(tree):
        if isinstance(node, (ast.Module, ast.ClassDef, ast.FunctionDef, ast.AsyncFunctionDef)) and node.body:
            first = node.body[0]
            if isinstance(first, ast.Expr) and isinstance(first.value, ast.Constant):
                docstrings.add(id(first.value))
    return [(n.lineno, n.value) for n in ast.walk(tree)
            if isinstance(n, ast.Constant) and isinstance(n.value, str) and id(n) not in docstrings]


@pytest.mark.parametrize("name", WHOLE)
def test_no_references_outside_the_repository(name):
    found = [f"{f.relative_to(ROOT)}:{i}: {ref}" for f in _files(name)
             for i, line in enumerate(f.read_text(encoding="utf-8").splitlines(), start=1)
             for ref in outside_references(line)]
    assert found == []


def test_the_code_prints_no_references_outside_the_repository():
    found = [f"{f.relative_to(ROOT)}:{line}: {ref}" for f in sorted((ROOT / "src").rglob("*.py"))
             for line, text in printable_strings(f.read_text(encoding="utf-8")) for ref in outside_references(text)]
    assert found == []


def test_the_cli_help_names_nothing_outside_the_repository():
    """Every subcommand's --help, as a user reads it."""
    from twin.cli import COMMANDS, build_parser

    for name in COMMANDS:
        sub = build_parser(name)._subparsers._group_actions[0].choices[name]
        assert outside_references(sub.format_help()) == [], name


def test_the_reference_check_catches_what_it_checks():
    text = 'see PAPER.md s. 2, ../shared/DOMAIN.md, API_NOTES 4, issue 13 and Issues 3; not "tissue 5" or docs/paper.md'
    assert outside_references(text) == ["PAPER.md", "../shared", "DOMAIN.md", "API_NOTES", "issue 13", "Issues 3"]
    assert [t for _, t in printable_strings('"""doc PAPER.md"""\nX = "PAPER.md"\n')] == ["PAPER.md"]
