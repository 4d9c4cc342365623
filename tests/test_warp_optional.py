"""Without MuJoCo Warp installed, --engine warp is one line and exit status 2 (and the C engines run as ever)."""

import sys

import pytest

from twin import SimOptions, load_model, simulate
from twin.cli import main
from twin.core.errors import InputError


@pytest.fixture
def no_warp(monkeypatch):
    for name in ("warp", "mujoco_warp"):
        monkeypatch.setitem(sys.modules, name, None)  # import raises ImportError


def test_engine_warp_without_the_packages_is_one_line_and_status_2(no_warp, capsys, tmp_path):
    for argv in (["simulate"], ["sweep", "--lhs", "4", "--out", str(tmp_path / "s.csv")]):
        assert main(argv + ["--engine", "warp"]) == 2
        err = capsys.readouterr().err.strip().splitlines()
        assert len(err) == 1 and "pip install -e '.[gpu]'" in err[0], err
    assert not (tmp_path / "s.csv").exists()


def test_the_api_says_the_same(no_warp):
    twin = load_model()
    with pytest.raises(InputError, match="MuJoCo Warp"):
        simulate(twin, options=SimOptions(engine="warp"))
