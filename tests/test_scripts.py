"""The study scripts run: every script in scripts/ imports against today's API, and its quick mode
(the same code at a tiny budget) runs to the end in this process and writes its outputs where it
is told, never into docs/ or models/; a script that cannot run fails here, not a reader. The
benchmark's reference row still calls the reference the tests use."""

import importlib.util
import sys
from pathlib import Path

import pytest

from twin import Machine, SpinProfile
from twin.core.design import PRESETS
from twin.core.metrics import Windows

ROOT = Path(__file__).resolve().parent.parent
SCRIPTS = sorted((ROOT / "scripts").glob("*.py"))

# Each script's quick mode: its arguments, "{out}" standing for an empty folder.
QUICK = {
    "bench.py": ["--quick"],
    "bias_blindness.py": ["--quick"],
    "calibrate_shipped.py": ["--quick", "--out", "{out}"],
    "chunking.py": ["--quick"],
    "convergence.py": ["--quick", "--out", "{out}/convergence.json"],
    "example_recordings.py": ["--quick", "--out", "{out}"],
    "fmu_check.py": ["--quick"],
    "friction_convergence.py": ["--quick", "--out", "{out}/friction_convergence.json"],
    "measurement_accuracy.py": ["--quick", "--out", "{out}/measurement_accuracy"],
    "oob_study.py": ["--quick", "--figures", "{out}", "--json", "{out}/oob_study.json"],
    "optimizer_benchmark.py": ["--quick", "--out", "{out}"],
    "reproduce_paper.py": ["--quick", "--out", "{out}"],
    "rig_fit_study.py": ["--quick", "--out", "{out}/rig_fit_study.json"],
    "robust_study.py": ["--quick", "--out", "{out}"],
    "semiactive_study.py": ["--quick", "--out", "{out}"],
    "tilt_design.py": ["--quick", "--out", "{out}/tilt_design.md"],
    "walking.py": ["--quick", "--out", "{out}/walking.md"],
    "walking3d.py": ["--quick", "--out", "{out}/walking3d.md"],
}
# Further modes of a script, run after its quick mode in the same folder.
MORE = {
    "measurement_accuracy.py": [["--quick", "--checks"]],
    "semiactive_study.py": [["--quick", "--throughput"], ["--quick", "--convergence"]],
    "reproduce_paper.py": [[str(ROOT / "scripts" / "paper_grid.py"), "--quick", "--out", "{out}/paper_grid.csv",
                            "--ga", "{out}/ga_f3.json", "--ga", "{out}/ga_default_f3.json"]],
}
NOT_RUN = {
    "docs_numbers.py": "its quick claims are computed by tests/test_docs_numbers.py",
    "paper_grid.py": "its quick mode runs after reproduce_paper.py's, on that run's GA results",
    "gpu_bench.py": "its --quick compiles Warp's kernels (minutes); the warp engine's own tests cover its code",
    "viewer_screenshots.py": "it needs a browser (chromium and playwright), which the test extra does not install",
}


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


def test_every_script_has_a_quick_mode_the_suite_runs():
    names = {p.name for p in SCRIPTS}
    assert names - set(QUICK) - set(NOT_RUN) == set(), "give the new script a --quick mode and list it in QUICK"
    assert set(QUICK) | set(NOT_RUN) <= names


def repository_files() -> dict[str, float]:
    """What a quick mode must leave alone: the files of docs/ and models/, with their mtimes."""
    return {str(p): p.stat().st_mtime_ns for d in ("docs", "models") for p in (ROOT / d).rglob("*") if p.is_file()}


def run(path: Path, argv: list[str], out: Path, monkeypatch):
    monkeypatch.setattr(sys, "argv", [str(path), *argv])
    module = load(path, monkeypatch)
    code = module.main([a.format(out=out) for a in argv])
    assert code in (0, None), f"{path.name} {' '.join(argv)} returned {code}"


@pytest.mark.parametrize("name", sorted(QUICK), ids=lambda n: n.removesuffix(".py"))
def test_the_quick_mode_runs(name, tmp_path, monkeypatch, capsys):
    out = tmp_path / "out"
    out.mkdir()
    monkeypatch.chdir(tmp_path)  # a default path lands here
    before = repository_files()
    run(ROOT / "scripts" / name, QUICK[name], out, monkeypatch)
    for more in MORE.get(name, []):
        script = Path(more[0]) if more[0].endswith(".py") else ROOT / "scripts" / name
        run(script, more[1:] if more[0].endswith(".py") else more, out, monkeypatch)
    printed = capsys.readouterr().out
    assert printed.strip(), f"{name} printed nothing"
    assert repository_files() == before, f"{name} --quick wrote into docs/ or models/"
    if QUICK[name][-1] == "{out}" or "{out}/" in " ".join(QUICK[name]):
        assert any(out.iterdir()), f"{name} wrote nothing into its --out"


def test_the_benchmarks_loose_reference_runs(monkeypatch):
    bench = load(ROOT / "scripts" / "bench.py", monkeypatch)
    m = bench.loose_reference_metrics(PRESETS["paper"], Machine(), SpinProfile(duration_s=2.0),
                                      Windows(transient=(0.0, 1.0), steady=(1.0, 2.0)))
    assert m.status == "ok" and m.x_ss_amp_mm > 0
