import sys
from pathlib import Path

import pytest

sys.path.insert(0, str(Path(__file__).parent))


@pytest.fixture(scope="session")
def twin_model():
    from twin import load_model
    return load_model()


def pytest_collection_finish(session):
    """Remember how many tests this run holds, and whether it is the whole suite (no selection),
    for the published test count (tests/test_docs_numbers.py)."""
    config = session.config
    tests = (Path(__file__).parent).resolve()
    whole = (all(Path(str(a).split("::")[0]).resolve() in (tests, tests.parent) for a in config.args)
             and not config.getoption("keyword") and not config.getoption("markexpr")
             and not config.getoption("deselect", None) and not config.getoption("lf", False))
    config.stash[COLLECTED] = (len(session.items), whole)


COLLECTED = pytest.StashKey[tuple]()
