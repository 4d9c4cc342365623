"""One-at-a-time sensitivity of f1, f2, f3 and the stepping margin to each design variable
(the paper's Appendix B, Fig. 15: docs/paper.md#the-sensitivity-study), and normalised local sensitivities (elasticities).

The whole study is one batched evaluation: the design itself, every variable at +-each step, and
the +-h central-difference points of the elasticities.
"""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Callable, Sequence


from twin.core.design import PAPER_VARIABLES, Design
from twin.core.errors import InputError
from twin.evaluation.local import evaluate
from twin.core.machine import Machine
from twin.core.metrics import Metrics, Windows
from twin.model import admissible
from twin.model.twin_model import TwinModel, default_machine
from twin.core.profiles import SpinProfile
from twin.sim.simulation import SimOptions

DEFAULT_STEPS = (5.0, 10.0, 20.0, 30.0, 40.0, 50.0)  # % (the paper's), each used with both signs
OUTPUTS = ("f1", "f2", "f3", "stepping_margin_N")
DEFAULT_DESIGN = "paper-f3"  # the preset the paper's study runs around: its chosen optimum
ELASTICITY_STEP = 0.01  # relative central-difference step (the metrics are smooth well below it)


def default_design(variable_names: Sequence[str]) -> str | None:
    """The design preset a study runs around when none is given: the paper's f3 optimum on a model
    with the paper's variables, else None (the model's own design)."""
    return DEFAULT_DESIGN if tuple(variable_names) == PAPER_VARIABLES else None


def parse_steps(text: str) -> tuple[float, ...]:
    """'5,10,20' -> (5.0, 10.0, 20.0); each step a percentage in (0, 100)."""
    out = []
    for item in text.split(","):
        item = item.strip()
        try:
            v = float(item)
        except ValueError:
            raise InputError(f"`steps` must be comma-separated numbers (percent), got {item!r}") from None
        out.append(v)
    return check_steps(out)


def check_steps(steps: Sequence[float]) -> tuple[float, ...]:
    """Steps are magnitudes in percent, 0 < s < 100: -100 % would make k, c, zs or zd zero."""
    if not len(steps):
        raise InputError("`steps` needs at least one step")
    for s in steps:
        if isinstance(s, bool) or not isinstance(s, (int, float)) or not math.isfinite(s):
            raise InputError(f"step {s!r} is not a finite number")
        if not 0 < s < 100:
            raise InputError(f"step {s:g} % must be > 0 and < 100 (both signs are used; -100 % is non-physical)")
    return tuple(sorted({float(s) for s in steps}))


@dataclasses.dataclass(frozen=True)
class Row:
    """One design of the study: variable changed by step_pct (0: the design itself)."""

    variable: str
    step_pct: float
    value: float
    metrics: Metrics


@dataclasses.dataclass(frozen=True)
class Study:
    design: Design
    machine: Machine
    base: Metrics
    rows: tuple[Row, ...]  # per variable: -steps..., 0, +steps..., in the design's variable order
    # variable -> output -> (d output / d variable) * variable / |output|: +1 = output grows 1 % per %
    elasticities: dict[str, dict[str, float]]
    elasticity_step: float
    simulations: int

    def change_pct(self, row: Row, output: str) -> float:
        """% change of an output from the design's own value."""
        b = getattr(self.base, output)
        return 100.0 * (getattr(row.metrics, output) - b) / abs(b) if b else float("nan")

    def columns(self) -> dict[str, list]:
        """The Appendix-B-style table, one row per (variable, step)."""
        cols: dict[str, list] = {"variable": [], "step_pct": [], "value": []}
        for o in OUTPUTS:
            cols[o] = []
        cols["stepping_ok"] = []
        for o in OUTPUTS:
            cols[f"{o}_change_pct"] = []
        for r in self.rows:
            cols["variable"].append(r.variable)
            cols["step_pct"].append(r.step_pct)
            cols["value"].append(r.value)
            for o in OUTPUTS:
                cols[o].append(float(getattr(r.metrics, o)))
                cols[f"{o}_change_pct"].append(self.change_pct(r, o))
            cols["stepping_ok"].append(int(bool(r.metrics.stepping_ok)))
        return cols


def study_designs(design: Design, steps: Sequence[float], variables: Sequence[str],
                  h: float) -> tuple[list[tuple[str, float, Design]], list[tuple[str, Design, Design]]]:
    """The one-at-a-time designs (variable, step %, design) and the elasticity pairs (+h, -h)."""
    unknown = [v for v in variables if v not in design.names]
    if unknown:
        raise InputError(f"unknown design variable {unknown[0]!r}; expected some of {', '.join(design.names)}")
    zero = [v for v in variables if design[v] == 0]
    if zero:
        raise InputError(f"design variable(s) {', '.join(zero)} are 0 in this design: a change in % of them is "
                         "none; leave them out of `variables`")
    oat, pairs = [], []
    signed = sorted([-s for s in steps] + list(steps))
    for v in variables:
        x = getattr(design, v)
        for s in signed:
            oat.append((v, s, design.replace(**{v: x * (1 + s / 100)})))
        pairs.append((v, design.replace(**{v: x * (1 + h)}), design.replace(**{v: x * (1 - h)})))
    return oat, pairs


def check_steps_run(twin: TwinModel, oat: Sequence[tuple[str, float, Design]], free: bool = False) -> None:
    """InputError naming the first step whose design the model cannot run (twin.model.admissible: a
    declared range left, unless free; the law's pair put out of order), before any simulation."""
    for v, s, d in oat:
        try:
            admissible.check_designs(twin, [d], free)
        except InputError as e:
            raise InputError(f"the study's {s:+g} % step of {v} gives a design the model cannot run ({e}); give "
                             f"smaller `steps` (or `elasticity_step`), or leave {v} out of `variables`") from None


def sensitivity(twin: TwinModel, design: Design, machine: Machine | None = None,
                profile: SpinProfile | None = None, windows: Windows | None = None,
                options: SimOptions | None = None, steps: Sequence[float] = DEFAULT_STEPS,
                variables: Sequence[str] | None = None, elasticity_step: float = ELASTICITY_STEP,
                progress: Callable[[int], None] | None = None, backend=None) -> Study:
    """The paper's one-at-a-time study around design, plus elasticities, in one batched evaluation.

    Outputs are the raw f1, f2, f3 (1/m) and stepping margin (N) of each run; stepping_ok says
    whether the paper's GA would have counted the design dead. backend: any evaluator (a load set's,
    twin.evaluation.loads.LoadSets: each output is then its aggregate over the cases, the margin the
    worst case's). Every design of the study is checked before the first runs (a step that leaves a
    declared range or puts the law's pair out of order is refused by name, naming the step).
    """
    steps = check_steps(steps)
    if not 0 < elasticity_step < 0.5:
        raise InputError(f"elasticity step must be in (0, 0.5), got {elasticity_step!r}")
    machine = machine or default_machine(twin)
    variables = design.names if variables is None else tuple(variables)
    oat, pairs = study_designs(design, steps, variables, elasticity_step)
    h = 100 * elasticity_step
    check_steps_run(twin, oat + [(v, s, d) for v, dp, dm in pairs for s, d in ((h, dp), (-h, dm))],
                    (options or SimOptions()).beyond_declared)
    designs = [design] + [d for _, _, d in oat] + [d for _, dp, dm in pairs for d in (dp, dm)]
    got = evaluate(twin, designs, machine, profile, windows, options, progress, backend=backend)
    base, rest = got[0], got[1:]
    if base.status != "ok":
        raise InputError("the design's own simulation diverged; no sensitivity around it")
    by_var: dict[str, list[Row]] = {v: [] for v in variables}
    for (v, s, d), m in zip(oat, rest[:len(oat)]):
        by_var[v].append(Row(v, s, getattr(d, v), m))
    rows = []
    for v in variables:
        neg = [r for r in by_var[v] if r.step_pct < 0]
        pos = [r for r in by_var[v] if r.step_pct > 0]
        rows += neg + [Row(v, 0.0, getattr(design, v), base)] + pos
    elastic: dict[str, dict[str, float]] = {}
    tail = rest[len(oat):]
    for j, (v, _, _) in enumerate(pairs):
        mp, mm = tail[2 * j], tail[2 * j + 1]
        elastic[v] = {}
        for o in OUTPUTS:
            b = getattr(base, o)
            e = (getattr(mp, o) - getattr(mm, o)) / (2 * elasticity_step * abs(b)) if b and getattr(design, v) \
                else math.nan
            elastic[v][o] = float(e)
    return Study(design=design, machine=machine, base=base, rows=tuple(rows), elasticities=elastic,
                 elasticity_step=elasticity_step, simulations=len(designs))


def plot(study: Study, path, title: str = "") -> None:
    """Fig. 15 of the paper: % change of each output against % change of each variable (PNG)."""
    import io

    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    from twin.core.output import atomic_write_bytes

    labels = {"f1": "f1 (wobbling)", "f2": "f2 (steady span)", "f3": "f3 (steady + transient)",
              "stepping_margin_N": "stepping margin"}
    variables = list(dict.fromkeys(r.variable for r in study.rows))
    fig, axes = plt.subplots(2, 2, figsize=(10, 7.5), sharex=True)
    for ax, o in zip(axes.flat, OUTPUTS):
        for v in variables:
            rs = [r for r in study.rows if r.variable == v]
            ax.plot([r.step_pct for r in rs], [study.change_pct(r, o) for r in rs], marker="o", ms=3, label=v)
        ax.axhline(0, color="0.6", lw=0.8)
        ax.axvline(0, color="0.6", lw=0.8)
        ax.set_title(labels[o])
        ax.set_ylabel("% change")
        ax.grid(alpha=0.3)
    for ax in axes[-1]:
        ax.set_xlabel("% change of the variable")
    axes.flat[0].legend(ncol=3, fontsize=8)
    fig.suptitle(title or "One-at-a-time sensitivity")
    fig.tight_layout()
    buf = io.BytesIO()
    fig.savefig(buf, format="png", dpi=110)
    plt.close(fig)
    atomic_write_bytes(path, buf.getvalue())
