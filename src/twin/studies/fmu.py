"""The twin as a co-simulation FMU (FMI 2.0, built with pythonfmu): one design of a model on one
machine, which any FMI master (Simulink, a Modelica tool, fmpy) drives through its speed command.

The FMU carries what it runs as data in its resources, never a path on the machine that built it:
the model's exact MJCF text and every file it refers to (includes, attached parts, meshes), and the
design, machine and run options (twin_fmu.json). Its slave (twin.studies.fmu_slave) runs the twin
package, which must be importable in the Python that runs the FMU (with mujoco and numpy); the FMU
says so in its description, and fails to instantiate with one line saying so where it is not.
Inputs, outputs and stepping: twin.sim.cosim.
"""

from __future__ import annotations

import dataclasses
import json
import re
import tempfile
from pathlib import Path

import mujoco
import numpy as np

from twin.core.design import Design
from twin.core.errors import InputError
from twin.core.machine import Machine
from twin.core.output import atomic_write_bytes, check_writable
from twin.core.units import RPM
from twin.model.twin_model import TwinModel
from twin.core.profiles import SpinProfile
from twin.sim.cosim import ACCELERATION_COMMAND, SPEED_COMMAND, CoSim, inputs_of, outputs_of, profile_commands
from twin.sim.options import SimOptions

CONFIG = "twin_fmu.json"  # in the FMU's resources: what its slave runs
FORMAT = 1  # of that file; a slave refuses another
STOP_TIME_S = 12.0  # the FMU's default experiment: the paper's 12 s spin-up
MODEL_FOLDER = "model"
REQUIREMENT = ("this FMU runs the Python package twin (with mujoco and numpy): install twin in the Python that "
               "runs the FMU (pip install -e . in the twin repository)")


def script_of(identifier: str) -> str:
    """The FMU's main script: its slave class, and the one line a Python without twin gets instead."""
    return (f'"""The twin as a co-simulation FMU, written by `twin fmu` (twin.studies.fmu)."""\n'
            f"try:\n"
            f"    from twin.studies.fmu_slave import TwinSlave\n"
            f"except ImportError as e:\n"
            f"    raise ImportError({REQUIREMENT!r} + ' (' + str(e) + ')') from None\n\n\n"
            f"class {identifier}(TwinSlave):\n"
            f'    """The twin\'s FMU slave (twin.studies.fmu_slave.TwinSlave)."""\n')


@dataclasses.dataclass(frozen=True)
class Built:
    """What build_fmu wrote: the FMU's path, its model identifier, inputs, outputs, step and envelope."""

    path: Path
    identifier: str
    inputs: tuple[str, ...]
    outputs: tuple[str, ...]
    timestep_s: float
    top_validated_rpm: float
    envelope_note: str


def identifier_of(twin: TwinModel) -> str:
    """The FMU's model identifier (a C name: it names the FMU's binary): twin_ and the model's name."""
    name = re.sub(r"\W", "_", twin.name or Path(twin.where).stem or "model")
    return "twin_" + name.strip("_")


def _stored_files(twin: TwinModel) -> tuple[dict, dict[str, bytes]]:
    """The model part of the configuration and the files to store under MODEL_FOLDER (name -> content):
    the MJCF text, then each include and asset under a name of its own, mapped from the key MuJoCo looks
    it up by (which may be a path on the builder's machine: only the key travels, as a key)."""
    files = {"model.xml": twin.xml.encode("utf-8")}
    tables = {}
    for kind, items in (("includes", twin.files.includes), ("assets", twin.files.assets)):
        table = {}
        for i, (key, content) in enumerate(items):
            name = f"{kind}/{i}_{re.sub(r'[^A-Za-z0-9._-]', '_', Path(key).name)}"
            table[key] = name
            files[name] = content
        tables[kind] = table
    return {"folder": MODEL_FOLDER, "file": "model.xml", "where": twin.where, **tables}, files


def description_of(twin: TwinModel, sim: CoSim) -> str:
    inputs = ", ".join(s.name for s in sim.inputs)
    return (f"twin: a MuJoCo digital twin of a horizontal-axis washing machine's suspension ({Path(twin.where).name}, "
            f"one design on one machine), stepped at {sim.dt:g} s; inputs {inputs}; {REQUIREMENT}")


def build_fmu(twin: TwinModel, out: str | Path, design: Design | None = None, machine: Machine | None = None,
              options: SimOptions | None = None) -> Built:
    """Write the FMU of a design of twin on a machine, with the run options (None: the model's own), to
    out (a .fmu path, written atomically). The washer is built here first as the FMU will build it, so a
    design, machine or option that cannot run is refused now, not in the master."""
    out = Path(out)
    if out.suffix != ".fmu":
        raise InputError(f"`out` {str(out)!r} must be a .fmu file")
    check_writable(out, "`out`")
    try:
        from pythonfmu.builder import FmuBuilder
    except ImportError:
        raise InputError("building an FMU needs pythonfmu: pip install -e '.[fmu]'") from None
    options = options or SimOptions()
    design = twin.check_design(twin.design if design is None else design)
    machine = machine or twin.machine
    sim = CoSim(twin, design, machine, options)
    identifier = identifier_of(twin)
    model_part, files = _stored_files(twin)
    config = {"format": FORMAT, "identifier": identifier, "description": description_of(twin, sim),
              "twin_version": _version(), "mujoco_version": mujoco.__version__, "stop_time_s": STOP_TIME_S,
              "model": model_part, "design": design.as_dict(), "machine": machine.as_dict(),
              "options": {"timestep_s": options.timestep_s, "integrator": options.integrator,
                          "gravity": options.gravity, "check_step": options.check_step}}
    with tempfile.TemporaryDirectory(prefix="twin_fmu_") as tmp:
        root = Path(tmp)
        project = root / "project"
        for name, content in files.items():
            path = project / MODEL_FOLDER / name
            path.parent.mkdir(parents=True, exist_ok=True)
            path.write_bytes(content)
        (project / CONFIG).write_text(json.dumps(config, indent=1), encoding="utf-8")
        script = root / f"{identifier}.py"
        script.write_text(script_of(identifier), encoding="utf-8")
        built = FmuBuilder.build_FMU(script, dest=root / "out" / f"{identifier}.fmu",
                                     project_files=[project / MODEL_FOLDER, project / CONFIG],
                                     canHandleVariableCommunicationStepSize=True)
        atomic_write_bytes(out, Path(built).read_bytes())
    top = sim.top_validated
    note = (f"the step is validated up to {top / RPM:.0f} rpm ({sim.envelope_why})" if 0 < top < float("inf")
            else "the step is validated at any speed (its friction envelope)" if top > 0
            else f"the step is not validated at any speed ({sim.envelope_why})")
    return Built(out, identifier, tuple(s.name for s in inputs_of(twin)), tuple(s.name for s in outputs_of(twin)),
                 sim.dt, top / RPM, note)


def input_table(profile: SpinProfile, dt: float, duration_s: float | None = None) -> np.ndarray:
    """A spin profile as an input table for an FMI master (fmpy.simulate_fmu's input=): a row per
    communication point of one timestep dt from 0 to duration_s (None: the profile's), columns time,
    drum_speed_command and drum_acceleration_command, the commands twin's rollout holds over each step
    (twin.sim.cosim.profile_commands): driven so, with a communication step of dt, the FMU runs `twin simulate`."""
    duration_s = profile.duration_s if duration_s is None else duration_s
    t = np.arange(int(round(duration_s / dt)) + 1) * dt
    table = np.zeros(len(t), dtype=[("time", float), (SPEED_COMMAND.name, float), (ACCELERATION_COMMAND.name, float)])
    table["time"] = t
    table[SPEED_COMMAND.name], table[ACCELERATION_COMMAND.name] = profile_commands(profile, t, dt)
    return table


def _version() -> str:
    from importlib.metadata import PackageNotFoundError, version

    try:
        return version("twin")
    except PackageNotFoundError:
        return "unknown"
