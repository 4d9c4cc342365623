"""Files twin reads back are data with a schema: nothing in one can make twin run code (no pickle, no
eval), and anything malformed is refused by name, in one line, exit status 2: machine files, load
sets, sweep results and their settings, profiles, scheduler files, the live view's input."""

import io
import re
import json
import subprocess
import sys
from pathlib import Path

import pytest

import twin

from twin.cli import main
from twin.core.errors import InputError
from twin.core.machine import Machine

SRC = Path(twin.__file__).resolve().parent  # the twin package under test
SHORT = ["--duration", "3", "--transient", "0:1.5", "--steady", "2:3"]


def test_nothing_twin_reads_is_unpickled_or_evaluated():
    """Every reader, the optimizer's checkpoint (studies/optimize/checkpoint.py, JSON) included."""
    import re

    words = re.compile(r"\b(pickle\.loads?|cloudpickle\.loads?|eval|exec|marshal\.loads?|yaml\.load|literal_eval)\(|"
                       r"allow_pickle\s*=\s*True|\bshelve\.")
    found = sorted(f"{p.relative_to(SRC)}: {m.group(0)}" for p in SRC.rglob("*.py")
                   for m in words.finditer(p.read_text()))
    assert not found


# -- machine files ---------------------------------------------------------------------------------------------
@pytest.mark.parametrize("data, text", [
    ({"machine": {"group_mass_kg": 40.0}, "unbalance_mass_kg": 5.0}, "holds 'unbalance_mass_kg' beside \"machine\""),
    ({"machine": 5}, "\"machine\" must be an object"),
    ([1, 2], "must be an object"),
    ({"group_mass_kg": "heavy"}, "group_mass_kg must be a finite number"),
    ({"mass": 40}, "unknown machine parameter 'mass'"),
])
def test_a_machine_file_is_refused_by_name_unless_every_key_is_a_parameter(tmp_path, data, text):
    f = tmp_path / "m.json"
    f.write_text(json.dumps(data))
    with pytest.raises(InputError, match="machine file") as e:
        Machine.load(f)
    assert text in str(e.value) and "\n" not in str(e.value)


def test_a_machine_file_holds_its_parameters_at_top_level_or_inside_machine_with_notes(tmp_path):
    f = tmp_path / "m.json"
    f.write_text(json.dumps({"_source": "by hand", "machine": {"_note": "x", "unbalance_mass_kg": 0.5}}))
    assert Machine.load(f) == Machine(unbalance_mass_kg=0.5)
    f.write_text(json.dumps({"unbalance_mass_kg": 0.5, "_fit": {"anything": [1]}}))
    assert Machine.load(f) == Machine(unbalance_mass_kg=0.5)


# -- sweep results and their settings, read back to resume ------------------------------------------------------
@pytest.fixture(scope="module")
def finished_sweep(tmp_path_factory):
    d = tmp_path_factory.mktemp("sweep")
    argv = ["sweep", "--lhs", "2", "--no-progress", *SHORT]
    assert main([*argv, "--out", str(d / "r.csv")]) == 0
    assert main([*argv, "--out", str(d / "r.parquet")]) == 0
    return d, argv


def _resume(d, argv, name, text, capsys):
    assert main([*argv, "--out", str(d / name)]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert text in err[-1] and err[-1].startswith("twin sweep: error:"), err[-1]


@pytest.mark.parametrize("edit, text", [
    (lambda rows: rows[:1] + [r.rsplit(",", 1)[0] + ",pwned" for r in rows[1:]], "holds 'pwned', not a status"),
    (lambda rows: rows[:1] + [",".join(c if i != rows[0].split(",").index("stepping_ok") else "2"
                                       for i, c in enumerate(r.split(","))) for r in rows[1:]],
     "'stepping_ok' holds values other than 0 and 1"),
    (lambda rows: [rows[0] + ",k"] + [r + ",1" for r in rows[1:]], "names a column twice"),
    (lambda rows: None, "does not read as twin sweep results"),
])
def test_a_tampered_results_file_is_refused_on_resume(finished_sweep, tmp_path, capsys, edit, text):
    d, argv = finished_sweep
    rows = (d / "r.csv").read_text().splitlines()
    (d / "t.csv").write_text("\n".join(edit(rows)) + "\n" if edit(rows) else "")
    if edit(rows) is None:
        (d / "t.csv").write_bytes(b"\x80\x04\x95garbage\n")
    (d / "t.csv.sweep.json").write_text((d / "r.csv.sweep.json").read_text())
    _resume(d, argv, "t.csv", text, capsys)


def test_tampered_parquet_and_settings_are_refused(finished_sweep, capsys):
    import pyarrow as pa
    import pyarrow.parquet as pq

    d, argv = finished_sweep
    table = pq.read_table(d / "r.parquet")
    (d / "q.parquet.sweep.json").write_text((d / "r.parquet.sweep.json").read_text())
    pq.write_table(table.set_column(table.column_names.index("f3"), "f3", pa.array(["a", "b"])), d / "q.parquet")
    _resume(d, argv, "q.parquet", "column 'f3' holds string, not numbers", capsys)
    (d / "q.parquet").write_bytes(b"PAR1 not a parquet file PAR1")
    _resume(d, argv, "q.parquet", "does not read as Parquet", capsys)
    (d / "s.csv").write_text((d / "r.csv").read_text())
    (d / "s.csv.sweep.json").write_text("[1, 2]")
    _resume(d, argv, "s.csv", "is not a twin sweep's settings", capsys)


# -- other inputs ----------------------------------------------------------------------------------------------
def test_profiles_load_sets_and_scheduler_files_refuse_what_they_do_not_define(tmp_path):
    from twin.core.profiles import SpinProfile
    from twin.evaluation import loads
    from twin.evaluation.backend import scheduler_address

    p = tmp_path / "p.csv"
    for text, msg in (("t,rpm,note\n0,0,a\n3,900,b\n", "holds column(s) ['note'] beside t and rpm"),
                      ("t,rpm,t\n0,0,0\n3,900,3\n", "names a column twice")):
        p.write_text(text)
        with pytest.raises(InputError, match=re.escape(msg)):
            SpinProfile.from_csv(p)
    with pytest.raises(InputError, match="description must be text"):
        loads.from_dict({"description": 5, "case": [{"name": "a"}]})
    s = tmp_path / "s.json"
    s.write_text('{"address": 5}')
    with pytest.raises(InputError, match="must be text like tcp://HOST:PORT"):
        scheduler_address(str(s))


def test_the_live_view_reads_data_frames_only(tmp_path):
    """The helper's input is JSON frames: a pickle on it is refused by name (nothing runs), status 2."""
    import pickle

    from twin.recording import live

    marker = tmp_path / "ran"

    class Crafted:  # unpickled, it would create the marker: code run from the input
        def __reduce__(self):
            return (Path.touch, (marker,))

    payload = pickle.dumps(Crafted())
    frame = len(payload).to_bytes(8, "little") + payload
    p = subprocess.run([sys.executable, "-m", "twin.recording.live", "sweep", "rerun+http://127.0.0.1:1/proxy"],
                       input=frame, capture_output=True, timeout=60)
    assert p.returncode == 2 and b"malformed input: a frame that is not JSON" in p.stderr
    assert not marker.exists()
    frames = live._frames(io.BytesIO(live.encode({"fitness": "f3"}) + live.encode(["close", []])))
    assert next(frames) == {"fitness": "f3"}
    with pytest.raises(live.BadStep, match="not one of chunk"):  # a method a sweep's step may not call
        list(live._steps("sweep", frames))
    item = ["chunk", [[[0.5]], [1.0]]]
    assert json.loads(live.encode(item)[8:]) == item
