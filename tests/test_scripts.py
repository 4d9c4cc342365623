"""The study scripts still import against today's API (they are run by hand, not by the suite), and
the benchmark's reference row still calls the reference the tests use."""

import importlib.util
import sys
from pathlib import Path

import pytest

from twin import Machine, SpinProfile
from twin.core.design import PRESETS
from twin.core.metrics import Windows

SCRIPTS = sorted((Path(__file__).resolve().parent.parent / "scripts").glob("*.py"))


def load(path: Path, monkeypatch):
    name = f"script_{path.stem}"
    spec = importlib.util.spec_from_file_location(name, path)
    module = importlib.util.module_from_spec(spec)
    monkeypatch.setitem(sys.modules, name, module)  # its dataclasses look their module up
    monkeypatch.setattr(sys, "path", list(sys.path))  # a script may put tests/ on it
    spec.loader.exec_module(module)  # each script runs its work only under __main__
    return module


@pytest.mark.parametrize("path", SCRIPTS, ids=[p.stem for p in SCRIPTS])
def test_every_script_imports(path, monkeypatch):
    monkeypatch.setattr(sys, "argv", [str(path)])
    module = load(path, monkeypatch)
    assert callable(getattr(module, "main", None)), f"{path.name} has no main()"


def test_the_benchmarks_loose_reference_runs(monkeypatch):
    bench = load(Path(__file__).resolve().parent.parent / "scripts" / "bench.py", monkeypatch)
    m = bench.loose_reference_metrics(PRESETS["paper"], Machine(), SpinProfile(duration_s=2.0),
                                      Windows(transient=(0.0, 1.0), steady=(1.0, 2.0)))
    assert m.status == "ok" and m.x_ss_amp_mm > 0
