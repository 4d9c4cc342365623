"""Which values a model can run: machine values that act on it, design values inside the ranges it
declares, and no value the model makes physically impossible. The one home of these rules.

- A machine value that cannot act on the model is refused by name: the unbalance's axial offset
  (unbalance_offset_m) on a model whose tub cannot rock and whose stepping criteria read no moment
  (offset_acts). Every other machine value acts on every model.
- A machine value the model makes impossible is refused: an unbalance outside the drum (drum_extent:
  the drum's geoms along and across its axis).
- A design value outside the range the model declares (twin:bounds:VAR, or the span of
  twin:levels:VAR) is refused unless the caller leaves the declared ranges on purpose (`free`:
  SimOptions.beyond_declared, the commands' --beyond-declared). The paper's six on a model that
  declares no range for them have none (their eight gene levels are the paper's search grid).
- The law parameters that must stay ordered (on_rpm <= off_rpm, off_mm <= on_mm) are checked as
  pairs, row by row (check_table) or over a design space's ranges (check_space), never one value
  against the model's own design.

Physical values of each target (a stiffness >= 0, ...) are the variables' own rule
(variables.check_value, applied by TwinModel.check_design on every run).
"""

from __future__ import annotations

import dataclasses
import math
import weakref
from collections.abc import Sequence

import mujoco
import numpy as np

from twin.core.design import Design
from twin.core.errors import InputError
from twin.core.machine import Machine
from twin.model import control as control_mod
from twin.model import variables as variables_mod

OFFSET = "unbalance_offset_m"
OPT_IN = "`beyond_declared=True`"  # how a caller leaves the declared ranges on purpose
REL_TOL = 1e-9  # a value this close to a bound (relative) lies on it: decimal text of the same number


def offset_acts(twin) -> bool:
    """Whether the unbalance's axial offset changes a run: the tub can rock (a free joint), or the
    model's feet make the stepping criteria read the group's moment on the cabinet. On a tub that
    only slides in its plane, with no feet, the offset's moment goes into the joints unseen: every
    measure is the same at any offset."""
    c = twin.contract
    return c.tub_free or bool(c.feet)


@dataclasses.dataclass(frozen=True)
class DrumExtent:
    """Where the drum's geoms reach, in the drum body's frame (its axis along y): y_min .. y_max
    along the axis, radius_m at most from it (the corners of each geom's bounding box)."""

    y_min: float
    y_max: float
    radius_m: float


_DRUMS: weakref.WeakKeyDictionary = weakref.WeakKeyDictionary()


def drum_extent(twin) -> DrumExtent | None:
    """The drum's extent (DrumExtent), or None for a drum drawn without geoms (nothing to bound)."""
    if twin in _DRUMS:
        return _DRUMS[twin]
    c = twin.contract
    model = twin.spec().compile()
    data = mujoco.MjData(model)
    mujoco.mj_kinematics(model, data)
    drum = int(model.jnt_bodyid[model.joint(c.drum_joint).id])
    unbalance = model.body(c.unbalance).id

    def below(body: int, root: int) -> bool:
        while body > 0:
            if body == root:
                return True
            body = int(model.body_parentid[body])
        return False

    geoms = [g for g in range(model.ngeom) if below(int(model.geom_bodyid[g]), drum)
             and not below(int(model.geom_bodyid[g]), unbalance)]
    extent = None
    if geoms:
        signs = np.array([[sx, sy, sz] for sx in (-1, 1) for sy in (-1, 1) for sz in (-1, 1)], float)
        rot, origin = data.xmat[drum].reshape(3, 3), data.xpos[drum]
        points = []
        for g in geoms:
            centre, half = model.geom_aabb[g, :3], model.geom_aabb[g, 3:]
            corners = centre + signs * half  # in the geom's frame
            world = data.geom_xpos[g] + corners @ data.geom_xmat[g].reshape(3, 3).T
            points.append((world - origin) @ rot)  # in the drum's frame
        p = np.concatenate(points)
        extent = DrumExtent(float(p[:, 1].min()), float(p[:, 1].max()), float(np.hypot(p[:, 0], p[:, 2]).max()))
    _DRUMS[twin] = extent
    return extent


def machine_problem(twin, machine: Machine) -> str | None:
    """Why the model cannot run this machine (a value that cannot act, or cannot be), or None."""
    own = twin.machine.unbalance_offset_m
    ey = machine.unbalance_offset_m
    if not offset_acts(twin) and not math.isclose(ey, own, rel_tol=REL_TOL, abs_tol=1e-12):
        return (f"{OFFSET} = {ey:g} m does not act on {twin.name}: its tub cannot rock and it has no feet, so "
                f"the unbalance's axial offset changes no measure; leave {OFFSET} at the model's {own:g} m, or use "
                "a model with a free tub or feet (washer3d, washer2d_floor, washer3d_floor)")
    drum = drum_extent(twin)
    if drum is not None:
        tol = REL_TOL * max(abs(drum.y_min), abs(drum.y_max), drum.radius_m)
        if not drum.y_min - tol <= ey <= drum.y_max + tol:
            return (f"{OFFSET} = {ey:g} m puts the unbalance outside the drum of {twin.name}, which reaches "
                    f"{drum.y_min:g} .. {drum.y_max:g} m along its axis")
        if machine.unbalance_radius_m > drum.radius_m + tol:
            return (f"unbalance_radius_m = {machine.unbalance_radius_m:g} m puts the unbalance outside the drum of "
                    f"{twin.name}, whose geoms lie within {drum.radius_m:.4g} m of its axis")
    return None


def check_machine(twin, machine: Machine) -> Machine:
    """The machine, or InputError naming the value this model cannot run (machine_problem)."""
    bad = machine_problem(twin, machine)
    if bad:
        raise InputError(bad)
    return machine


# -- design values: the declared ranges ----------------------------------------------------------------
def declared_range(v: variables_mod.Variable) -> tuple[float, float, str] | None:
    """(low, high, where it is declared) of a variable, or None when the model declares no range."""
    if v.bounds is not None:
        return v.bounds[0], v.bounds[1], f"twin:bounds:{v.name}"
    if v.levels is not None:
        return v.levels[0], v.levels[-1], f"twin:levels:{v.name}"
    return None


def range_problem(v: variables_mod.Variable, value: float) -> str | None:
    """Why value lies outside v's declared range (with how to run it anyway), or None."""
    r = declared_range(v)
    if r is None:
        return None
    lo, hi, where = r
    tol = REL_TOL * max(abs(lo), abs(hi))
    if lo - tol <= value <= hi + tol:
        return None
    unit = f" {v.unit}" if v.unit else ""
    return (f"{v.name} = {value:g}{unit} lies outside the range the model declares for it, {lo:g} .. {hi:g}{unit} "
            f"({where}); to run it on purpose, give {OPT_IN}")


# -- whole designs, row by row --------------------------------------------------------------------------
def _row_text(names: Sequence[str], row) -> str:
    return ", ".join(f"{n} = {float(x):g}" for n, x in zip(names, row))


def check_table(twin, names: Sequence[str], values: np.ndarray, free: bool = False,
                label=lambda i: f"design {i}") -> None:
    """InputError, naming the first offending row (label(i)), unless every row of values (n, len(names),
    the model's variables in its order) is a design the model can run: each value physical for its
    targets and (unless free) inside its declared range, and the law's ordered pairs in order in
    that row. Each distinct value of a column is checked once; pairs are compared as whole columns."""
    values = np.asarray(values, float).reshape(-1, len(names))
    if tuple(names) != twin.variable_names:
        raise InputError(f"the designs' variables ({', '.join(names) or 'none'}) are not this model's "
                         f"({', '.join(twin.variable_names) or 'none'})")
    if not len(values):
        return
    for j, v in enumerate(twin.variables):
        column = values[:, j]
        for x in np.unique(column):
            bad = variables_mod.check_value(v, float(x)) or (None if free else range_problem(v, float(x)))
            if bad:
                i = int(np.flatnonzero(column == x)[0])
                what = bad if bad.startswith(f"{v.name} = ") else f"{v.name} = {x:g} {bad}"
                raise InputError(f"{label(i)}: {what}")
    law = twin.contract.control
    if law is None:
        return
    params = {name: np.full(len(values), x) for name, x in law.values.items()}
    driven = {}
    for j, v in enumerate(twin.variables):
        for t in v.targets:
            if t.kind == variables_mod.CONTROL:
                params[t.attr] = t.factor * values[:, j]
                driven[t.attr] = j
    for lo, hi in control_mod.ORDERED:
        if lo in params and hi in params:
            bad = np.flatnonzero(params[lo] > params[hi])
            if bad.size:
                i = int(bad[0])
                cols = sorted({driven[p] for p in (lo, hi) if p in driven})
                row = _row_text([names[j] for j in cols], values[i, cols])
                raise InputError(f"{label(i)} ({row}): twin:control:{lo} ({params[lo][i]:g}) must not exceed "
                                 f"twin:control:{hi} ({params[hi][i]:g})")


def check_designs(twin, designs: Sequence[Design], free: bool = False) -> None:
    """check_table over distinct designs (each first checked to give the model's variables)."""
    distinct = list(dict.fromkeys(designs))
    for d in distinct:
        if not isinstance(d, Design) or d.names != twin.variable_names:
            twin.check_design(d)  # its one-line reason: not a Design, or other variables
    values = np.array([d.as_tuple() for d in distinct], float).reshape(len(distinct), len(twin.variable_names))
    check_table(twin, twin.variable_names, values, free,
                label=lambda i: "design " + _row_text(twin.variable_names, values[i]) if len(distinct) > 1
                else "the design")


# -- a design space -------------------------------------------------------------------------------------
def check_space(twin, space, machine: Machine, free: bool = False) -> None:
    """InputError, before any run, when a design space holds a design the model cannot run with this
    machine: a gene range outside a declared one (unless free); law parameters that some designs of
    the space would put out of order (compared as ranges, so [0, 10] against [20, 30] can never
    invert); and, each gene at each end of its range with the others where the space keeps them
    (their base value, brought into their own range), then every gene at its low and at its high end
    together: every design value physical, masses adding up to less than the group mass."""
    genes = {g.name: g for g in space.genes if g.name in twin.variable_names}
    ends = {n: (min(g.levels), max(g.levels)) if g.levels is not None else (g.low, g.high) for n, g in genes.items()}
    for v in twin.variables:
        if v.name in ends and not free:
            for x in ends[v.name]:
                bad = range_problem(v, x)
                if bad:
                    raise InputError(f"the design space holds designs outside the model's declared ranges: {bad}")
    law = twin.contract.control
    if law is not None:
        spans = {name: (x, x) for name, x in law.values.items()}
        for v in twin.variables:
            for t in v.targets:
                if t.kind == variables_mod.CONTROL:
                    lo, hi = ends.get(v.name, (space.base[v.name], space.base[v.name]))
                    spans[t.attr] = tuple(sorted((t.factor * lo, t.factor * hi)))
        bad = control_mod.inversions(spans)
        if bad:
            raise InputError(f"the design space holds designs whose law is out of order: {bad[0]}")
    base = {n: space.base[n] for n in twin.variable_names}
    for n, (lo, hi) in ends.items():
        base[n] = min(max(base[n], lo), hi)
    trials = [(f"{n} = {x:g}", {n: x}) for n, (lo, hi) in ends.items() for x in (lo, hi)]
    for side, k in (("low", 0), ("high", 1)):
        if len(ends) > 1:
            trials.append((f"every gene at its {side} end", {n: e[k] for n, e in ends.items()}))
    for what, values in trials:
        design = Design.of(twin.variable_names, [values.get(n, base[n]) for n in twin.variable_names])
        try:
            twin.edits(design, machine)
        except InputError as e:
            raise InputError(f"the design space holds designs this machine cannot run ({what}): {e}") from None
