"""The shipped models and machines: their names, where they live, and which machine a run uses by
default (the one home of that rule)."""

from __future__ import annotations

from importlib import resources
from pathlib import Path
from typing import Protocol

from twin.core.design import PAPER_VARIABLES
from twin.core.machine import Machine
from twin.model import variables as variables_mod

MODELS = ("washer2d", "washer3d", "washer2d_floor", "washer2d_sidemotor", "washer2d_semiactive",
          "washer2d_feedback", "washer3d_floor")


def models_dir() -> Path:
    """The directory of shipped models (package data, so it works from any install)."""
    return Path(str(resources.files("twin") / "models"))


def default_model_path() -> Path:
    return models_dir() / "washer2d.xml"


def resolve_model_path(name_or_path: str | Path | None) -> Path:
    """A path to a model: a file path, or the name of a shipped model (e.g. 'washer2d')."""
    if name_or_path is None:
        return default_model_path()
    p = Path(name_or_path)
    if p.suffix != ".xml" and str(name_or_path) in MODELS:
        return models_dir() / f"{name_or_path}.xml"
    return p


DEFAULT_MACHINE = "rig"  # fitted to the paper's rig (twin calibrate; models/rig.json)


def resolve_machine_path(name: str) -> Path:
    """A machine file: a path, or the name of a shipped machine (rig, paper-sim)."""
    p = Path(name)
    shipped = models_dir() / f"{name}.json"
    if p.suffix != ".json" and not p.exists() and shipped.exists():
        return shipped
    return p


class Loaded(Protocol):
    """What the catalogue reads of a loaded model (twin.model.twin_model.TwinModel)."""

    where: str
    machine: Machine
    variables: tuple[variables_mod.Variable, ...]
    variable_names: tuple[str, ...]



def paper_rig(twin: Loaded) -> bool:
    """Whether a model declares the paper's six variables, and besides them at most a semi-active
    law's parameters (the paper's machine with controlled dampers is still the paper's rig)."""
    names = twin.variable_names
    six = len(PAPER_VARIABLES)
    return names[:six] == PAPER_VARIABLES and all(
        t.kind == variables_mod.CONTROL for v in twin.variables[six:] for t in v.targets)


def default_machine(twin: Loaded, name: str | None = None) -> Machine:
    """The machine a run uses: the named one ('model': the model file's own), else, by default, rig on
    a shipped model of the paper's rig (paper_rig: the paper's six variables, perhaps with a
    semi-active law's), else the model's own.
    The one home of this rule: every command and every API function given no machine (simulate,
    evaluate, the backends, load sets, sweep, optimize, envelope, sensitivity, calibrate, modes,
    compile, export_xml) run this machine, so a notebook and the command line give the same numbers."""
    if name is None:
        shipped = Path(twin.where).resolve().parent == models_dir().resolve()
        name = DEFAULT_MACHINE if shipped and paper_rig(twin) else "model"
    if name == "model":
        return twin.machine
    return Machine.load(resolve_machine_path(name), base=twin.machine)
