"""What the batch layout (chunk size, thread count, backend: which designs share one MjModel) may
change, as docs/usage.md#determinism states it: nothing, bit for bit, where no constraint solver runs
over several worlds of one MjModel (the paper's models, the semi-active ones, and the contact models,
one world per MjModel); on washer2d_sidemotor, whose friction dampers need the constraint solver and
whose worlds are batched, its tolerance scales with the batch's mean inertia: results agree to
LAYOUT_RTOL, and a sweep resumed with other chunk boundaries is complete but not byte for byte."""

import numpy as np
import pytest

from twin import load_model
from twin.core.metrics import Windows
from twin.core.profiles import SpinProfile
from twin.evaluation.backend import LocalBackend
from twin.evaluation.local import evaluate
from twin.sim import engine
from twin.sim.options import SimOptions
from twin.studies import sweep as sw

LAYOUT_RTOL = 2e-8  # docs/usage.md#determinism; measured at most 9.3e-9 (scripts/chunking.py, 32 designs, 12 s)
PROFILE = SpinProfile(duration_s=2.0)
WINDOWS = Windows(transient=(0.0, 1.0), steady=(1.5, 2.0))


class Interrupting(LocalBackend):
    """Ctrl-C (KeyboardInterrupt) after `after` chunks, as a user stopping a sweep."""

    def __init__(self, after):
        self.after = after

    def run_chunks(self, *args):
        for k, item in enumerate(super().run_chunks(*args)):
            if k == self.after:
                raise KeyboardInterrupt
            yield item


def table(metrics) -> np.ndarray:
    keys = sorted({k for m in metrics for k in m.as_dict()})
    return np.array([[float(m.as_dict().get(k, np.nan)) for k in keys] for m in metrics])


def largest_relative_difference(a: np.ndarray, b: np.ndarray) -> float:
    d = np.where(np.isnan(a) & np.isnan(b), 0.0, np.abs(a - b))
    return float(np.max(np.divide(d, np.abs(a), out=np.zeros_like(d), where=d > 0)))


def designs(twin, n):
    space = twin.space()
    return space.designs(space.lhs(n, 0))


@pytest.mark.parametrize("name, n", [("washer2d", 6), ("washer2d_floor", 3)])
def test_without_a_batched_constraint_solver_the_layout_changes_nothing(name, n):
    twin = load_model(name)
    assert engine.plan(twin).kind == "plain" or engine.plan(twin).worlds == 1
    ds = designs(twin, n)
    one = evaluate(twin, ds, None, PROFILE, WINDOWS, SimOptions(chunk=1, nthread=1))
    many = evaluate(twin, ds, None, PROFILE, WINDOWS, SimOptions(chunk=4, nthread=2))
    assert np.array_equal(table(one), table(many), equal_nan=True)


@pytest.fixture(scope="module")
def sidemotor():
    twin = load_model("washer2d_sidemotor")
    plan = engine.plan(twin)
    assert plan.kind == "constraints" and plan.worlds > 1  # what the statement is about
    return twin


def test_a_batched_constraint_solver_agrees_within_the_stated_bound(sidemotor):
    ds = designs(sidemotor, 8)
    one = table(evaluate(sidemotor, ds, None, PROFILE, WINDOWS, SimOptions(chunk=1, nthread=1)))
    for options in (SimOptions(chunk=8, nthread=1), SimOptions(chunk=8, nthread=2)):
        many = table(evaluate(sidemotor, ds, None, PROFILE, WINDOWS, options))
        assert largest_relative_difference(one, many) <= LAYOUT_RTOL


def test_a_resume_with_other_chunk_boundaries_is_complete_and_within_the_bound(sidemotor, tmp_path):
    plan = sw.lhs_plan(8, 0, sidemotor.space(), (), sidemotor.machine)
    full, part = tmp_path / "full.csv", tmp_path / "part.csv"
    sw.run_sweep(sidemotor, plan, full, profile=PROFILE, windows=WINDOWS, options=SimOptions(chunk=8))
    with pytest.raises(sw.SweepInterrupted):
        sw.run_sweep(sidemotor, plan, part, profile=PROFILE, windows=WINDOWS, options=SimOptions(chunk=3),
                     backend=Interrupting(after=1))
    res = sw.run_sweep(sidemotor, plan, part, profile=PROFILE, windows=WINDOWS, options=SimOptions(chunk=3))
    assert (res.resumed, res.evaluated) == (3, 5)
    a, b = sw.read_results(full), sw.read_results(part)
    assert list(a) == list(b) and list(b["index"]) == list(range(8))  # every design once, in index order
    assert list(a["status"]) == list(b["status"])
    numbers = [c for c in a if c not in ("index", "status")]
    got = largest_relative_difference(np.column_stack([a[c] for c in numbers]).astype(float),
                                      np.column_stack([b[c] for c in numbers]).astype(float))
    assert got <= LAYOUT_RTOL
