"""The commands twin prints for the user to run next work where they are printed: they start with
the executable the user called (a bare `twin` only when PATH finds that one), carry the model,
machine and options of the run that printed them, write into a folder that exists and replace no
file."""

import os
import shlex
import subprocess
import sys
from pathlib import Path

import pytest

from twin.cli import build_parser, common
from twin.cli.simulate import next_step

ROOT = Path(__file__).resolve().parents[1]


def parsed(*argv):
    return build_parser(argv[0]).parse_args(list(argv))


def hinted(line: str) -> list[str]:
    """The command of a `next: COMMAND  explanation` line, as words."""
    assert line.startswith("next: "), line
    return shlex.split(line.removeprefix("next: ").split("  ", 1)[0])


def test_the_executable_is_the_one_called(tmp_path, monkeypatch):
    venv = tmp_path / ".venv" / "bin"
    venv.mkdir(parents=True)
    script, python = venv / "twin", venv / "python"
    for f in (script, python):
        f.write_text("#!/bin/sh\n")
        f.chmod(0o755)
    monkeypatch.chdir(tmp_path)
    monkeypatch.setattr(sys, "executable", str(python))
    monkeypatch.setenv("PATH", "/usr/bin:/bin")
    monkeypatch.setattr(sys, "argv", [str(script), "simulate"])
    assert common.invocation() == ".venv/bin/twin"  # not on PATH: the path, as typed from here
    monkeypatch.setenv("PATH", f"{venv}:/usr/bin:/bin")
    assert common.invocation() == "twin"  # an activated venv: the bare name finds this one
    monkeypatch.setattr(sys, "argv", [str(ROOT / "src" / "twin" / "__main__.py"), "simulate"])
    assert common.invocation() == "python -m twin"
    monkeypatch.setenv("PATH", "/usr/bin:/bin")
    assert common.invocation() == ".venv/bin/python -m twin"
    monkeypatch.chdir(ROOT / "docs")  # below nothing of the venv: absolute
    assert common.invocation() == f"{python} -m twin"
    monkeypatch.setattr(sys, "argv", ["/somewhere/pytest"])  # called from Python: the module form
    assert common.invocation() == f"{python} -m twin"


def test_the_hint_carries_the_model_machine_and_options(tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)
    (tmp_path / "out").mkdir()
    args = parsed("simulate", "--model", "washer3d_floor", "--set", "ey=-0.15", "--set", "k=6000", "--rpm", "1000",
                  "--steady", "10:12", "--dt", "0.0025", "--design", "paper", "--record", "out/floor.rrd",
                  "--json", "out/floor.json")
    words = hinted(next_step(args))
    i = words.index("optimize")
    again = build_parser("optimize").parse_args(words[i:])
    assert again.model == "washer3d_floor" and again.rpm == 1000.0 and again.dt == 0.0025
    assert again.steady == (10.0, 12.0)
    assert again.set == ["ey=-0.15"]  # the machine's --set, not the design the optimiser searches
    assert again.design is None and again.json is None
    assert again.record == "out/ga.rrd"  # beside the user's own recording
    (tmp_path / "out" / "ga.rrd").write_text("a user's file")
    assert build_parser("optimize").parse_args(hinted(next_step(args))[i:]).record == "out/ga-2.rrd"


def test_the_hint_without_a_recording_reruns_this_run(tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)
    args = parsed("simulate", "--model", "washer2d_semiactive", "--design", "paper-f3", "--set", "c_hi=900",
                  "--no-gravity", "--json", "semi.json")
    words = hinted(next_step(args))
    i = words.index("simulate")
    again = build_parser("simulate").parse_args(words[i:])
    assert (again.model, again.design, again.set, again.gravity) == ("washer2d_semiactive", "paper-f3", ["c_hi=900"],
                                                                      False)
    assert again.record == "run.rrd" and again.json is None  # no recordings/ here: this folder


def test_a_real_run_prints_a_hint_that_starts_with_its_executable(tmp_path):
    exe = Path(sys.executable).with_name("twin")
    if not exe.is_file():
        pytest.skip("no twin script beside this Python")
    env = {**os.environ, "PATH": "/usr/bin:/bin"}
    run = subprocess.run([str(exe), "simulate", "--duration", "2", "--transient", "0:1", "--steady", "1:2",
                          "--rpm", "300", "--tau", "0.3"], cwd=tmp_path, env=env, capture_output=True, text=True)
    assert run.returncode == 0, run.stderr
    line = next(x for x in run.stderr.splitlines() if x.startswith("next: "))
    words = hinted(line)
    assert words[0] == str(exe) and words[1] == "simulate"  # not on PATH, not below this folder: absolute
    again = build_parser("simulate").parse_args(words[1:])
    assert (again.duration, again.transient, again.steady, again.rpm, again.tau) == (2.0, (0.0, 1.0), (1.0, 2.0),
                                                                                     300.0, 0.3)
    assert again.record == "run.rrd"
