"""The FMU's slave: the FMI 2.0 co-simulation interface (pythonfmu's Fmi2Slave) over twin.sim.cosim.

It runs inside the FMU, in the Python that runs it (which must have the twin package), from what the
FMU carries in its resources (twin.studies.fmu writes it): the model's MJCF and the files it refers
to, and the design, machine and run options as data. Inputs and outputs are twin.sim.cosim's
signals, one FMI Real each, named as there. Bad input (a value that is not a finite number, a
communication step that is not a whole number of timesteps) and a run that diverges make doStep
fail with one log line saying why; a drum past the step's validated envelope logs one warning.
"""

from __future__ import annotations

import json
import math
import sys
from pathlib import Path

import mujoco
from pythonfmu import DefaultExperiment, Fmi2Causality, Fmi2Slave, Fmi2Variability, Real
from pythonfmu.enums import Fmi2Status

from twin.core.design import Design
from twin.core.errors import TwinError
from twin.core.machine import Machine
from twin.model.files import Files, one_line
from twin.model.twin_model import TwinModel
from twin.sim.cosim import (ACCELERATION_COMMAND, DAMPER_COMMAND, SPEED_COMMAND, STEP_REL_TOL, CoSim, Signal,
                            inputs_of, outputs_of)
from twin.sim.options import SimOptions
from twin.studies.fmu import CONFIG, FORMAT



KEYS = {"": {"format", "identifier", "description", "twin_version", "mujoco_version", "stop_time_s", "model",
              "design", "machine", "options"},
        "model": {"folder", "file", "where", "includes", "assets"},
        "options": {"timestep_s", "integrator", "gravity", "check_step"}}


def read_config(resources: str | Path) -> tuple[dict, TwinModel]:
    """The FMU's configuration and its model, from its resources folder (the files it carries, never a
    path on the machine that built it). A configuration that is not what twin.studies.fmu writes is
    refused by name (TwinError), never guessed at."""
    root = Path(resources)
    where = f"this FMU's {CONFIG}"
    try:
        config = json.loads((root / CONFIG).read_text(encoding="utf-8"))
    except (OSError, UnicodeDecodeError, ValueError) as e:
        raise TwinError(f"{where} cannot be read ({one_line(e)}): rebuild the FMU with `twin fmu`") from None
    if not isinstance(config, dict) or config.get("format") != FORMAT:
        raise TwinError(f"{where} is not format {FORMAT}, the one this twin reads: rebuild the FMU with `twin fmu`")
    for part, keys in KEYS.items():
        held = config if not part else config.get(part)
        if not isinstance(held, dict) or set(held) != keys:
            got = sorted(held) if isinstance(held, dict) else type(held).__name__
            raise TwinError(f"{where}: {part or 'the file'} holds {got}, not {sorted(keys)}: rebuild the FMU "
                            "with `twin fmu`")
    m = config["model"]
    folder = root / m["folder"]

    def stored(table: dict) -> tuple[tuple[str, bytes], ...]:
        try:
            return tuple((key, (folder / name).read_bytes()) for key, name in table.items())
        except OSError as e:
            raise TwinError(f"{where} names a model file the FMU does not hold ({one_line(e)})") from None

    files = Files(str(folder), stored(m["includes"]), stored(m["assets"]))
    try:
        xml = (folder / m["file"]).read_text(encoding="utf-8")
    except OSError as e:
        raise TwinError(f"{where} names a model file the FMU does not hold ({one_line(e)})") from None
    return config, TwinModel(xml, where=f"{m['where']} (carried in the FMU)", files=files)


def runs_of(config: dict, twin: TwinModel) -> tuple[Design, Machine, SimOptions]:
    """The design, machine and run options an FMU's configuration gives."""
    values = config["design"]
    design = Design.of(twin.variable_names, [float(values[n]) for n in twin.variable_names])
    return design, Machine.from_dict(config["machine"]), SimOptions(**config["options"])


class TwinSlave(Fmi2Slave):
    """One washer of the twin as an FMI 2.0 co-simulation slave (see the module doc)."""

    def __init__(self, **kwargs):
        super().__init__(**kwargs)
        # pythonfmu empties the FMU script's module when it frees an instance; taken out of sys.modules now,
        # the next instance in this process (a second run of the FMU) imports it afresh instead of the husk.
        if type(self).__module__ != __name__:
            sys.modules.pop(type(self).__module__, None)
        config, twin = read_config(self.resources)
        design, machine, options = runs_of(config, twin)
        self.sim = CoSim(twin, design, machine, options)
        self.modelName = config["identifier"]
        self.description = config["description"]
        self.author = "twin"
        self.version = config["twin_version"]
        self.default_experiment = DefaultExperiment(start_time=0.0, stop_time=config["stop_time_s"],
                                                    step_size=self.sim.dt)
        self.start_time = 0.0
        self.given = {s.name: 0.0 for s in inputs_of(twin)}
        self.problem: str | None = None
        if mujoco.__version__ != config["mujoco_version"]:
            self.log(f"twin: this FMU was built with mujoco {config['mujoco_version']} and runs mujoco "
                     f"{mujoco.__version__}: its results may differ from the builder's in the last digits",
                     Fmi2Status.warning)
        for s in inputs_of(twin):
            self.register_variable(Real(s.name, causality=Fmi2Causality.input, variability=Fmi2Variability.continuous,
                                        start=0.0, description=_described(s),
                                        getter=lambda n=s.name: self.given[n],
                                        setter=lambda v, n=s.name: self._set(n, v)))
        for s in outputs_of(twin):
            self.register_variable(Real(s.name, causality=Fmi2Causality.output, variability=Fmi2Variability.continuous,
                                        description=_described(s), getter=lambda n=s.name: self._output(n)))

    def _set(self, name: str, value: float) -> None:
        """An input as the master sets it: taken at once when valid (the outputs follow it), else kept
        to refuse the next doStep with."""
        self.given[name] = value
        try:
            self.sim.set_inputs(**{_KEYS[name]: value})
        except TwinError as e:
            self.problem = one_line(e)
        else:
            if self.problem and self.problem.startswith(f"input {name} "):
                self.problem = None

    def _output(self, name: str) -> float:
        try:
            return self.sim.outputs()[name]
        except TwinError:  # a diverged run: its outputs are no numbers (doStep said why)
            return math.nan

    def setup_experiment(self, start_time: float, stop_time=None, tolerance=None) -> None:
        self.start_time = float(start_time)

    def do_step(self, current_time: float, step_size: float) -> bool:
        at = self.start_time + self.sim.time
        if self.problem is None and abs(current_time - at) > STEP_REL_TOL * self.sim.dt:
            self.problem = (f"doStep from t = {current_time:.9g} s, but the FMU stands at t = {at:.9g} s: it steps "
                            "on from where it is (it cannot go back or skip ahead)")
        if self.problem is None:
            try:
                self.sim.step(step_size)
            except TwinError as e:
                self.problem = one_line(e)
        for note in self.sim.notes:
            self.log(note, Fmi2Status.warning)
        self.sim.notes.clear()
        if self.problem is not None:
            self.log(f"twin: {self.problem}", Fmi2Status.error)
            return False
        return True


_KEYS = {SPEED_COMMAND.name: "speed", ACCELERATION_COMMAND.name: "acceleration", DAMPER_COMMAND.name: "damper"}


def _described(s: Signal) -> str:
    return f"{s.description} [{s.unit}]"
