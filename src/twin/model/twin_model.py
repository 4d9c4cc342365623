"""The MJCF model: load and check it by name, apply a design and machine, compile, export exactly.

TwinModel is the loaded, checked model; its jobs live beside it: files and the exact export
(twin.model.files), the drawn geometry (twin.model.geometry), the design table and the writer
(twin.model.design_table, twin.model.writer), the compiled-model checks (twin.model.compiled), and
the shipped models and machines (twin.model.catalogue). Their public names are importable from
here too.
"""

from __future__ import annotations

import dataclasses
from pathlib import Path

import mujoco
import numpy as np

from twin.core import names
from twin.core.design import PAPER_VARIABLES, Design
from twin.core.errors import InputError, ModelError
from twin.core.machine import Machine
from twin.core.units import GRAVITY  # the gravity a run switches on where the model's <option> has none
from twin.model import admissible, compiled
from twin.model import control as control_mod
from twin.model import drive_loop
from twin.model import statics
from twin.model import variables as variables_mod
from twin.model import writer
from twin.model.catalogue import (DEFAULT_MACHINE, MODELS, default_machine, default_model_path, models_dir,
                                  paper_rig, resolve_machine_path, resolve_model_path)
from twin.model.compiled import ANCHOR_TOL_M, MASS_REL_TOL
from twin.model.contract import Contract, add_sensors, resolve
from twin.model.design_table import DesignTable
from twin.model.files import ASSET_DIRS, ASSET_KINDS, Files, exact_xml, one_line, read_files, spec_from
from twin.model.geometry import AnchorFrame, Geometry, geometry, rot_x
from twin.model.writer import INTEGRATORS, REST_TOL, Drawn, Edits, integrator_name

__all__ = ["ANCHOR_TOL_M", "ASSET_DIRS", "ASSET_KINDS", "AnchorFrame", "DEFAULT_MACHINE", "DesignTable", "Drawn",
           "Edits", "Files", "GRAVITY", "Geometry", "INTEGRATORS", "MASS_REL_TOL", "MODELS", "ModelOptions",
           "PAPER_VARIABLES", "REST_TOL", "TwinModel", "default_machine", "default_model_path", "exact_xml",
           "hold_cabinet", "integrator_name", "load_model", "models_dir", "paper_rig", "read_files",
           "resolve_machine_path", "resolve_model_path", "rot_x", "spec_from"]


@dataclasses.dataclass(frozen=True)
class ModelOptions:
    """The model's own <option> values a run uses unless SimOptions overrides them."""

    timestep_s: float
    integrator: str
    gravity: tuple[float, float, float]

    @property
    def gravity_on(self) -> bool:
        return any(g != 0 for g in self.gravity)


class TwinModel:
    """A checked MJCF washer model. Holds its XML text (so it travels to workers as text)."""

    def __init__(self, xml: str, where: str = "<string>", files: Files | None = None):
        self.xml = xml
        self.where = where
        self.files = files or Files()
        spec = spec_from(xml, where, self.files)
        contract = resolve(spec, where)
        add_sensors(spec, contract)
        try:
            base = spec.compile()
        except Exception as e:
            raise ModelError(f"{where}: cannot compile MJCF: {one_line(e)}") from None
        self.geometry = geometry(spec, base, contract, where)
        writer.check_anchor_sharing(contract, where)
        writer.check_dead_bands(spec, contract, where)
        if contract.rest_length == "equilibrium":
            writer.check_rest_lengths(spec_from(self.xml, self.where, self.files), contract, self.geometry, where)
        self.contract = c = self._settle_variables(spec, contract)
        tub, ub = base.body(c.tub).id, base.body(c.unbalance).id
        a = base.actuator(c.spin_actuator).id
        self.drawn = Drawn(
            contract=c, geometry=self.geometry,
            # Group bodies other than the tub and the unbalance (drum, motor, ...): their mass comes from
            # the XML (or a mass variable); the tub body takes what the machine's group mass leaves.
            fixed_group_mass=float(base.body_subtreemass[tub] - base.body_mass[tub] - base.body_mass[ub]),
            base_masses={b.name: float(spec.body(b.name).mass) for b in spec.bodies if b.name},
            # a controlled damper's off state is its own damping, as the XML draws it (or a variable sets it)
            damping_xml={d: float(base.tendon_damping[base.tendon(d).id]) for d in (c.control.dampers if c.control else ())},
            drive_gear=float(base.actuator_gear[a, 0]),
            drive_xml=(bool(base.actuator_forcelimited[a]), *(float(v) for v in base.actuator_forcerange[a])),
            loop=drive_loop.drawn(base, c.spin_actuator, c.drum_joint, where))
        self.machine = compiled.read_machine(spec, base, c)
        o = spec.option
        self.options = ModelOptions(float(o.timestep), integrator_name(o.integrator),
                                    tuple(float(g) for g in o.gravity))

    # -- variables and the model's own design -------------------------------------------------------------
    def _settle_variables(self, spec: mujoco.MjSpec, c: Contract) -> Contract:
        """Read the model's own design; an implied paper variable the layout does not support is
        dropped with a note (a declared or listed one whose targets disagree is an error)."""
        vectors = self.geometry.vectors()
        tilt = self.geometry.tilt
        exact = None
        declared = spec.numeric(names.NUMERIC_DESIGN)
        if declared is not None and len(declared.data) == len(c.variables):
            exact = dict(zip(c.variable_names, (float(x) for x in declared.data)))
        keep, notes, problems = [], list(c.notes), []
        for v in c.variables:
            _, bad = variables_mod.read_values(spec, (v,), vectors, tilt=tilt)
            if bad and v.optional:
                notes.append(f"{v.name} not implied: " + bad[0].split(": ", 1)[1])
            elif bad:
                problems += bad
            else:
                keep.append(v)
        if problems:
            raise ModelError(f"{self.where}: " + "; ".join(problems), problems)
        c = dataclasses.replace(c, variables=tuple(keep), notes=tuple(notes))
        self.design, _ = variables_mod.read_values(spec, c.variables, vectors, exact, tilt)
        for v in c.variables:
            bad = variables_mod.check_value(v, self.design[v.name])
            if bad:
                raise ModelError(f"{self.where}: variable {v.name!r} = {self.design[v.name]:g} in the XML {bad}")
        return c

    @property
    def name(self) -> str:
        return spec_from(self.xml, self.where, self.files).modelname

    @property
    def variables(self) -> tuple[variables_mod.Variable, ...]:
        return self.contract.variables

    @property
    def variable_names(self) -> tuple[str, ...]:
        return self.contract.variable_names

    def spec(self) -> mujoco.MjSpec:
        """A fresh, independent MjSpec of the model as written, plus the sensors twin reads and the
        controlled dampers' actuators (twin.model.control)."""
        spec = spec_from(self.xml, self.where, self.files)
        add_sensors(spec, self.contract)
        control_mod.add_actuators(spec, self.contract.control, self.drawn.damping_xml)
        return spec

    def check_design(self, design: Design) -> Design:
        """The design if it gives exactly this model's variables with physical values, else InputError."""
        if not isinstance(design, Design):
            raise InputError(f"a design must be a twin.Design, got {type(design).__name__}")
        want = self.variable_names
        if design.names != want:
            missing = [n for n in want if n not in design.names]
            extra = [n for n in design.names if n not in want]
            detail = "; ".join(([f"missing {', '.join(missing)}"] if missing else [])
                               + ([f"unknown {', '.join(extra)}"] if extra else [])) or "in another order"
            raise InputError(f"the design's variables ({', '.join(design.names) or 'none'}) are not this model's "
                             f"({', '.join(want) or 'none'}): {detail}")
        for v in self.variables:
            bad = variables_mod.check_value(v, design[v.name])
            if bad:
                raise InputError(f"design {v.name} = {design[v.name]:g} {bad}")
        law = self.contract.control
        if law is not None:
            bad = control_mod.check_params(law.law, self.control_values(design))
            if bad:
                raise InputError(f"design {design.as_dict()}: {bad[0]}")
        return design

    def check_space(self, space, machine: Machine, free: bool = False) -> None:
        """InputError, before any run, when a design space holds a design this machine cannot run
        (twin.model.admissible.check_space; free: leave the declared ranges on purpose)."""
        admissible.check_space(self, space, machine, free)

    def control_values(self, design: Design) -> dict[str, float]:
        """The law's parameters with a design: its control variables' values, the rest as the XML gives."""
        return writer.control_values(self.contract, design)

    def space(self):
        """The design space the model declares: each variable's levels or bounds (the paper's 8
        levels for k c xs zs xd zd that declare neither). InputError if a variable has no range."""
        from twin.core.space import PAPER_LEVELS, DesignSpace, Gene

        genes, loose = [], []
        for v in self.variables:
            if v.levels is not None:
                genes.append(Gene(v.name, v.levels[0], v.levels[-1], v.levels))
            elif v.bounds is not None:
                genes.append(Gene(v.name, *v.bounds))
            elif v.name in PAPER_VARIABLES:
                lv = PAPER_LEVELS[v.name]
                genes.append(Gene(v.name, lv[0], lv[-1], lv))
            else:
                loose.append(v.name)
        if loose:
            raise InputError(f"variable(s) {', '.join(loose)} of {self.where} have no range: declare "
                             f"<numeric name=\"twin:levels:{loose[0]}\" .../> or twin:bounds:{loose[0]}, or give "
                             "`space='FILE.toml'`")
        return DesignSpace(tuple(genes), self.design, f"model:{self.name}")


    # -- writing a design and machine into a spec ---------------------------------------------------------
    def gravity_vector(self, gravity: bool | None = None) -> np.ndarray:
        """The gravity a run uses: the model's own (None), or on (the model's vector, else -9.81 z) / off."""
        own = np.array(self.options.gravity, float)
        if gravity is None:
            g = own
        elif gravity:
            g = own if self.options.gravity_on else np.array([0.0, 0.0, -GRAVITY])
        else:
            g = np.zeros(3)
        if self.contract.needs_gravity and not np.any(g):
            why = ("its cabinet stands on feet" if self.contract.cabinet_free else
                   "its feet need the machine's weight" if self.contract.feet else "it declares twin:gravity")
            raise InputError(f"{self.where} cannot run without gravity ({why})")
        return g

    def edits(self, design: Design, machine: Machine) -> Edits:
        """Every value the design and machine set, checked (InputError for an impossible pair).

        The one source of what a design changes (twin.model.writer.edits, keyed by the design table):
        build_spec writes these into a spec, twin.sim.engine into a compiled model. Equilibrium-mode
        rest lengths under gravity come later (carry_weight).
        """
        self.check_design(design)
        admissible.check_machine(self, machine)
        return writer.edits(self.drawn, design, machine)

    def build_spec(self, design: Design, machine: Machine, gravity: bool | None = None,
                   timestep_s: float | None = None, integrator: str | None = None) -> mujoco.MjSpec:
        """The model's spec with the design, machine and run options written in (the single editing path).

        Rest lengths of equilibrium-mode springs under gravity need the compiled model; use
        compile() / export_xml(), which finish them.
        """
        return self._spec_edits(design, machine, gravity, timestep_s, integrator)[0]

    def _spec_edits(self, design: Design, machine: Machine, gravity: bool | None,
                    timestep_s: float | None, integrator: str | None) -> tuple[mujoco.MjSpec, Edits]:
        e = self.edits(design, machine)
        spec = self.spec()
        writer.write_spec(spec, e)
        writer.write_options(spec, self.gravity_vector(gravity), timestep_s, integrator)
        return spec, e

    def build(self, design: Design | None, machine: Machine | None, gravity: bool | None,
              timestep_s: float | None = None, integrator: str | None = None, trim=None):
        """(spec, model) of a design and machine, checked; trim(spec), if given, edits the spec before it
        compiles (twin.sim.engine leaves out parts its runs do not need). The spec keeps the drawn lengths of
        equilibrium-mode springs (export_xml notes the rest lengths that ran)."""
        design = self.design if design is None else design
        machine = machine or default_machine(self)
        spec, edits = self._spec_edits(design, machine, gravity, timestep_s, integrator)
        if trim is not None:
            trim(spec)
        try:
            model = spec.compile()
        except Exception as e:
            raise ModelError(f"{self.where}: cannot compile MJCF with this design: {one_line(e)}") from None
        want = {"gravity": tuple(float(x) for x in self.gravity_vector(gravity)),
                "timestep": float(self.options.timestep_s if timestep_s is None else timestep_s),
                "integrator": self.options.integrator if integrator is None else integrator}
        compiled.check_options(model, want, self.where)
        if self.contract.rest_length == "equilibrium" and np.any(model.opt.gravity):
            self.carry_weight(model)
        self.check_compiled(spec, model, machine, edits=edits)
        return spec, model

    def carry_weight(self, model: mujoco.MjModel, data: mujoco.MjData | None = None) -> None:
        """Shorten the springs so they hold the group's weight at the drawn pose (equilibrium mode)."""
        writer.carry_weight(model, self.contract, self.where, data)

    def check_compiled(self, spec: mujoco.MjSpec, model: mujoco.MjModel, machine: Machine,
                       data: mujoco.MjData | None = None, edits: Edits | None = None,
                       table: DesignTable | None = None) -> None:
        """The masses and unbalance that run must be the machine's, or a ModelError that says why not;
        with edits, every value the design and machine wrote must be in the compiled model
        (twin.model.compiled.check_compiled; data: a scratch MjData, table: the model's DesignTable)."""
        compiled.check_compiled(spec, model, machine, self.contract, self.where, data, edits, table)

    def compile(self, design: Design | None = None, machine: Machine | None = None,
                gravity: bool | None = None, timestep_s: float | None = None,
                integrator: str | None = None) -> mujoco.MjModel:
        """The MjModel of a design and machine (None: the model's own design, the default machine:
        default_machine), checked after compiling."""
        return self.build(design, machine, gravity, timestep_s, integrator)[1]

    def rest_pose(self, model: mujoco.MjModel, data: mujoco.MjData | None = None) -> np.ndarray | None:
        """qpos where the group rests in a compiled model, or None when the drawn pose already does
        (always in equilibrium mode). twin.model.statics explains how it is found; data: a scratch MjData."""
        if self.contract.rest_length == "equilibrium":
            return None
        tub, group, ub, drum = writer.group_ids(model, self.contract)
        return statics.rest_pose(model, tub, group, ub, drum, np.asarray(model.opt.gravity), data)

    def export_xml(self, design: Design | None = None, machine: Machine | None = None,
                   gravity: bool | None = None, timestep_s: float | None = None,
                   integrator: str | None = None) -> str:
        """MJCF text of the model as it runs with the design, machine and options; reloading it
        reproduces them exactly."""
        spec, model = self.build(design, machine, gravity, timestep_s, integrator)
        note = None
        if self.contract.rest_length == "equilibrium" and np.any(model.opt.gravity):
            ran = ", ".join(f"{e.name} {float(model.tendon_lengthspring[model.tendon(e.name).id][0])!r} m"
                            for e in self.contract.elements if model.tendon_stiffness[model.tendon(e.name).id] > 0)
            note = (f" exported by twin. twin:rest_length equilibrium: springlength holds the drawn lengths, and the "
                    f"springs carry the group's weight with the rest lengths twin derives from them; as run: {ran} ")
        return exact_xml(spec, note, self.files.folder if self.files.assets else "")


def hold_cabinet(twin: TwinModel) -> TwinModel:
    """The same machine with its cabinet held still: the cabinet's free joint removed, its feet and
    floor touching nothing. The 3D stepping criteria still judge the forces on its feet, as on a
    fixed cabinet, so a design can be optimised against them without the contact simulation and
    then run on the cabinet standing free. A cabinet already held is returned as it is."""
    if not twin.contract.cabinet_free:
        return twin
    spec = spec_from(twin.xml, twin.where, twin.files)
    body = spec.body(twin.contract.cabinet)
    for j in [j for j in spec.joints if j.parent.name == body.name]:
        spec.delete(j)
    for name in twin.contract.feet + ((twin.contract.floor,) if twin.contract.floor else ()):
        g = spec.geom(name)
        g.contype = g.conaffinity = 0
    try:
        spec.compile()
    except Exception as e:
        raise ModelError(f"{twin.where}: cannot hold the cabinet still: {one_line(e)}") from None
    return TwinModel(exact_xml(spec), where=f"{twin.where} (cabinet held)")


def load_model(path: str | Path | None = None) -> TwinModel:
    """Load and check a model file (default: the shipped washer2d.xml, or a shipped model's name)."""
    p = resolve_model_path(path)
    if p.is_dir():
        raise ModelError(f"model path {str(p)!r} is a directory, not an MJCF file")
    try:
        xml = p.read_text(encoding="utf-8-sig")
    except FileNotFoundError:
        raise ModelError(f"model file {str(p)!r} not found") from None
    except (OSError, UnicodeDecodeError) as e:
        raise ModelError(f"cannot read model file {str(p)!r}: {one_line(e)}") from None
    return TwinModel(xml, where=str(p), files=read_files(p, xml))
