import sys
from pathlib import Path

import pytest

sys.path.insert(0, str(Path(__file__).parent))


@pytest.fixture(scope="session")
def twin_model():
    from twin import load_model
    return load_model()


@pytest.fixture
def cli(capsys):
    """`twin ARGV` run in this process, through the CLI's main: cli("simulate", ...) gives (exit status,
    stdout, stderr). A test about what a command does or says uses it (a subprocess pays Python's,
    mujoco's and rerun's start-up again, about 0.5 s); the exit path through a real process keeps
    its own subprocess tests (tests/test_cli_simulate.py). argparse's errors leave main by
    SystemExit: its status is returned the same way."""
    from twin.cli import main

    def run(*argv: str) -> tuple[int, str, str]:
        capsys.readouterr()
        try:
            rc = main(list(argv))
        except SystemExit as e:
            rc = e.code
        out, err = capsys.readouterr()
        return rc, out, err

    return run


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
