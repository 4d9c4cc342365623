"""Outputs respect the path they are given: a regular file is replaced atomically, anything else (a
FIFO, a device, "-" or a descriptor of the process such as /dev/stdout) is written in place and never
replaced by a rename. Never tried against the system's /dev/null: FIFOs in tmp_path stand for pipes,
a device node made here (as root) for a device, and a link to /proc/self/fd/N for /dev/stdout."""

import json
import os
import stat
import threading
from pathlib import Path

import pytest

import twin

from twin.cli import main
from twin.core import output
from twin.core.errors import InputError

SHORT = ["--duration", "3", "--transient", "0:1.5", "--steady", "2:3"]
SRC = Path(twin.__file__).resolve().parent  # the twin package under test


class Drain:
    """A FIFO in tmp_path and a thread reading it to the end (as `cat FIFO` would)."""

    def __init__(self, path: Path):
        self.path, self.data = path, b""
        os.mkfifo(path)
        self.thread = threading.Thread(target=self._read, daemon=True)
        self.thread.start()

    def _read(self):
        with open(self.path, "rb") as fh:
            self.data = fh.read()

    def result(self) -> bytes:
        self.thread.join(30)
        assert not self.thread.is_alive(), f"nothing closed {self.path}"
        return self.data


def is_fifo(p: Path) -> bool:
    return stat.S_ISFIFO(os.lstat(p).st_mode)


# -- the one writer ------------------------------------------------------------------------------------------
def test_a_fifo_and_a_link_to_one_are_written_in_place(tmp_path):
    fifo = Drain(tmp_path / "pipe")
    output.atomic_write_text(fifo.path, "one\n")
    assert fifo.result() == b"one\n" and is_fifo(fifo.path)
    target = Drain(tmp_path / "pipe2")
    link = tmp_path / "link"
    link.symlink_to(target.path)
    output.write_json(link, {"a": float("nan")})
    assert json.loads(target.result()) == {"a": None}
    assert link.is_symlink() and is_fifo(target.path)
    assert sorted(p.name for p in tmp_path.iterdir()) == ["link", "pipe", "pipe2"]  # no temporary file left


def test_a_regular_file_is_replaced_atomically_keeping_its_mode_and_a_link_to_it_stays(tmp_path):
    real, link = tmp_path / "real.json", tmp_path / "link.json"
    real.write_text("old")
    real.chmod(0o600)
    link.symlink_to(real.name)
    before = real.stat().st_ino
    output.write_json(link, {"x": 1})
    assert link.is_symlink() and json.loads(real.read_text()) == {"x": 1}
    assert real.stat().st_ino != before  # a new file renamed over the old one, not rewritten in place
    assert stat.S_IMODE(real.stat().st_mode) == 0o600
    new = tmp_path / "new.csv"
    output.atomic_write_text(new, "a\n")
    assert stat.S_IMODE(new.stat().st_mode) == output.default_file_mode()


@pytest.mark.skipif(os.geteuid() != 0, reason="making a device node needs root")
def test_a_device_is_written_not_replaced(tmp_path):
    dev = tmp_path / "null"  # a null device of our own, in tmp_path: the system's is never touched
    os.mknod(dev, stat.S_IFCHR | 0o666, os.makedev(1, 3))
    link = tmp_path / "out.json"
    link.symlink_to(dev)
    output.check_writable(link, "--json")
    output.write_json(link, {"x": 1})
    assert stat.S_ISCHR(os.stat(dev).st_mode) and link.is_symlink()


def test_the_process_descriptors_are_written_through_not_reopened(tmp_path, capsys):
    output.atomic_write_text("-", "to stdout\n")
    assert capsys.readouterr().out == "to stdout\n"
    r, w = os.pipe()  # /dev/stdout when standard output is a pipe: a link to /proc/self/fd/N
    link = tmp_path / "stdout"
    link.symlink_to(f"/proc/self/fd/{w}")
    assert output.descriptor(link) == w and output.rename_target(link) is None
    output.atomic_write_text(link, "through\n")
    os.close(w)
    with os.fdopen(r, "rb") as fh:
        assert fh.read() == b"through\n"
    f = tmp_path / "redirected.txt"  # /dev/stdout when standard output is a file: appended at its offset
    fd = os.open(f, os.O_WRONLY | os.O_CREAT)
    os.write(fd, b"head\n")
    link2 = tmp_path / "stdout2"
    link2.symlink_to(f"/proc/self/fd/{fd}")
    ino = f.stat().st_ino
    output.atomic_write_text(link2, "tail\n")
    os.close(fd)
    assert f.read_bytes() == b"head\ntail\n" and f.stat().st_ino == ino


def test_no_module_but_the_writer_renames_or_makes_temporary_files():
    """Every output goes through twin.core.output (the .rrd writer asks it where to rename)."""
    allowed = {SRC / "core" / "output.py", SRC / "recording" / "files.py"}
    found = [str(p.relative_to(SRC)) for p in SRC.rglob("*.py") if p not in allowed
             and any(w in p.read_text() for w in ("os.replace(", "os.rename(", ".rename(", "mkstemp(",
                                                   "NamedTemporaryFile(", "shutil.move("))]
    assert not found
    files = (SRC / "recording" / "files.py").read_text()
    assert "rename_target(" in files and files.count("os.replace(") == 1


# -- every command ------------------------------------------------------------------------------------------
def test_simulate_writes_every_output_into_fifos_and_leaves_them_fifos(tmp_path, capsys):
    drains = {flag: Drain(tmp_path / name) for flag, name in
              (("--json", "r.json"), ("--csv", "t.csv"), ("--export", "m.xml"), ("--record", "run.rrd"))}
    argv = ["simulate", *SHORT] + [x for flag, d in drains.items() for x in (flag, str(d.path))]
    assert main(argv) == 0
    got = {flag: d.result() for flag, d in drains.items()}
    assert json.loads(got["--json"])["status"] == "ok"
    assert got["--csv"].startswith(b"t_s,x_mm") and got["--export"].lstrip().startswith(b"<mujoco")
    assert len(got["--record"]) > 1000
    assert all(is_fifo(d.path) for d in drains.values())
    assert sorted(p.name for p in tmp_path.iterdir()) == sorted(d.path.name for d in drains.values())


def test_dash_is_standard_output_and_the_report_moves_to_stderr(capsys):
    assert main(["simulate", *SHORT, "--json", "-"]) == 0
    cap = capsys.readouterr()
    assert json.loads(cap.out)["status"] == "ok"  # stdout holds the JSON alone
    assert "f3 (1/m)" in cap.err
    assert main(["simulate", *SHORT, "--json", "-", "--csv", "-"]) == 2
    assert "--json and --csv both write to standard output" in capsys.readouterr().err


def test_a_sweep_streams_its_rows_into_a_fifo_or_standard_output(tmp_path, capsys):
    from twin.studies import sweep as sw

    fifo = Drain(tmp_path / "rows.csv")
    argv = ["sweep", "--lhs", "3", "--no-progress", *SHORT]
    assert main([*argv, "--out", str(fifo.path)]) == 0
    rows = fifo.result().decode().splitlines()
    assert rows[0].startswith("index,k,c") and [r.split(",")[0] for r in rows[1:]] == ["0", "1", "2"]
    assert is_fifo(fifo.path) and sorted(p.name for p in tmp_path.iterdir()) == ["rows.csv"]  # no sidecar
    capsys.readouterr()
    assert main([*argv, "--out", "-", "--top", "1"]) == 0
    cap = capsys.readouterr()
    assert cap.out.splitlines() == rows  # the same bytes on stdout; the summary and --top on stderr
    assert "best 1 feasible by f3" in cap.err
    assert sw.SweepFiles.for_output(tmp_path / "x.csv").meta.name == "x.csv.sweep.json"  # a file's sidecar
    with pytest.raises(InputError, match="is a directory"):
        output.check_writable(tmp_path, "--out")


@pytest.mark.parametrize("argv, text", [
    (["synth", "-"], "give --truth PATH"),
    (["optimize", "--checkpoint", "-"], "--checkpoint is read back by --resume"),
    (["simulate", "--record", "-"], "must end in .rrd"),
])
def test_outputs_that_cannot_go_to_standard_output_are_refused(argv, text, capsys):
    assert main([*argv, *SHORT]) == 2
    assert text in capsys.readouterr().err
