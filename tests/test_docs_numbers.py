"""The published quick numbers are today's: each claim of scripts/docs_numbers.py is found in its
page, and the quick ones computed again equal what the page says (a change that moves one fails
here until `python scripts/docs_numbers.py --write` moves the page)."""

import importlib.util
import sys
from pathlib import Path

import pytest

from conftest import COLLECTED

ROOT = Path(__file__).resolve().parents[1]
spec = importlib.util.spec_from_file_location("docs_numbers", ROOT / "scripts" / "docs_numbers.py")
docs_numbers = importlib.util.module_from_spec(spec)
sys.modules["docs_numbers"] = docs_numbers
spec.loader.exec_module(docs_numbers)
CLAIMS = docs_numbers.CLAIMS
HINT = "run `python scripts/docs_numbers.py --write` and commit the pages"


@pytest.mark.parametrize("claim", CLAIMS, ids=lambda c: c.name)
def test_every_claim_is_quoted_where_it_says(claim):
    assert claim.quoted(), f"{claim.page} no longer says '{claim.before}…{claim.after}'"


@pytest.mark.parametrize("claim", [c for c in CLAIMS if c.quick], ids=lambda c: c.name)
def test_quick_numbers_are_todays(claim):
    value = claim.compute()
    assert set(claim.quoted()) == {value}, f"{claim.page}: {claim.name} is {value} today; {HINT}"


def test_the_published_test_count_is_this_suites(request):
    n, whole = request.config.stash.get(COLLECTED, (None, False))
    if not whole:
        pytest.skip("the test count is checked on a run of the whole suite")
    (claim,) = [c for c in CLAIMS if c.name == "tests"]
    assert claim.quoted() == [str(n)], f"the suite holds {n} tests; {HINT}"


def test_the_checks_catch_a_moved_number(tmp_path):
    (tmp_path / "page.md").write_text("a short GA run (155 designs; and a short GA run (156 designs\n")
    claim = docs_numbers.Claim("x", "page.md", "a short GA run (", " designs", lambda: "156")
    assert claim.quoted(tmp_path) == ["155", "156"]
    assert claim.write("156", tmp_path) and claim.quoted(tmp_path) == ["156", "156"]
