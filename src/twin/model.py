"""The MJCF model: load and check it by name, apply a design and machine, compile, export exactly."""

from __future__ import annotations

import dataclasses
import math
import xml.etree.ElementTree as ET
from importlib import resources
from pathlib import Path

import mujoco
import numpy as np

from twin import names
from twin.contract import Contract, add_sensors, resolve
from twin.design import Design
from twin.errors import ModelError
from twin.machine import Machine

GRAVITY = 9.81  # m/s^2, used when a simulation asks for gravity
MODELS = ("washer2d", "washer3d", "washer2d_floor")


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


def _one_line(msg: str) -> str:
    return " ".join(str(msg).split())


def _spec_from(xml: str, where: str) -> mujoco.MjSpec:
    try:
        return mujoco.MjSpec.from_string(xml)
    except Exception as e:  # mujoco raises ValueError with the parser's message
        raise ModelError(f"{where}: cannot parse MJCF: {_one_line(e)}") from None


@dataclasses.dataclass(frozen=True)
class Geometry:
    """World positions at qpos0 that a design is laid out from."""

    tub_sites: dict[str, np.ndarray]
    cabinet_sites: dict[str, np.ndarray]
    cabinet_pos: np.ndarray
    cabinet_mat: np.ndarray


def _geometry(model: mujoco.MjModel, c: Contract) -> Geometry:
    data = mujoco.MjData(model)
    mujoco.mj_kinematics(model, data)
    cab = model.body(c.cabinet).id
    return Geometry(
        tub_sites={e.name: data.site(e.tub_site).xpos.copy() for e in c.elements},
        cabinet_sites={e.name: data.site(e.cabinet_site).xpos.copy() for e in c.elements},
        cabinet_pos=data.xpos[cab].copy(),
        cabinet_mat=data.xmat[cab].reshape(3, 3).copy(),
    )


def _numeric(spec: mujoco.MjSpec, name: str, default: float) -> float:
    n = spec.numeric(name)
    return float(n.data[0]) if n is not None and len(n.data) else default


class TwinModel:
    """A checked MJCF washer model. Holds its XML text (so it travels to workers as text)."""

    def __init__(self, xml: str, where: str = "<string>"):
        self.xml = xml
        self.where = where
        spec = _spec_from(xml, where)
        self.contract = resolve(spec, where)
        add_sensors(spec, self.contract)
        try:
            base = spec.compile()
        except Exception as e:
            raise ModelError(f"{where}: cannot compile MJCF: {_one_line(e)}") from None
        c = self.contract
        self.geometry = _geometry(base, c)
        tub, ub = base.body(c.tub).id, base.body(c.unbalance).id
        # Group bodies other than the tub and the unbalance (drum, motor, ...): fixed by the XML.
        self._fixed_group_mass = float(base.body_subtreemass[tub] - base.body_mass[tub] - base.body_mass[ub])
        self.design = self._read_design(spec)
        self.machine = self._read_machine(spec, base)

    @property
    def name(self) -> str:
        return _spec_from(self.xml, self.where).modelname

    def spec(self) -> mujoco.MjSpec:
        """A fresh, independent MjSpec of the model as written, plus the sensors twin reads."""
        spec = _spec_from(self.xml, self.where)
        add_sensors(spec, self.contract)
        return spec

    def space(self):
        """The design space the model declares (default: the paper's 8 levels per gene)."""
        from twin.space import PAPER_LEVELS, DesignSpace, Gene

        c = self.contract
        genes = []
        for v in (f for f in names_fields() if f in c.variables):
            if v in c.levels:
                lv = c.levels[v]
                genes.append(Gene(v, lv[0], lv[-1], lv))
            elif v in c.bounds:
                genes.append(Gene(v, *c.bounds[v]))
            else:
                lv = PAPER_LEVELS[v]
                genes.append(Gene(v, lv[0], lv[-1], lv))
        return DesignSpace(tuple(genes), self.design, f"model:{self.name}")

    # -- reading the model's own design and machine ------------------------------------------------
    def _vector(self, element: str) -> np.ndarray:
        return self.geometry.cabinet_sites[element] - self.geometry.tub_sites[element]

    def _read_design(self, spec: mujoco.MjSpec) -> Design:
        c = self.contract
        s1, d1 = c.springs[0], c.dampers[0]
        vs, vd = self._vector(s1.name), self._vector(d1.name)
        derived = [float(spec.tendon(s1.name).stiffness[0]) / s1.share,
                   float(spec.tendon(d1.name).damping[0]) / d1.share,
                   abs(float(vs[0])), abs(float(vs[2])), abs(float(vd[0])), abs(float(vd[2]))]
        # The design numeric keeps the exact values the sites were laid out from (a site position
        # minus a tub position is off in the last bit); the geometry wins wherever they disagree.
        declared = spec.numeric(names.NUMERIC_DESIGN)
        if declared is not None and len(declared.data) == len(derived):
            derived = [float(n) if math.isclose(n, v, rel_tol=1e-9, abs_tol=1e-12) else v
                       for n, v in zip(declared.data, derived)]
        design = Design(*derived)
        for e in c.elements:
            x, z = (design.xs, design.zs) if e.kind == "spring" else (design.xd, design.zd)
            v = self._vector(e.name)
            if not np.allclose(np.abs(v[[0, 2]]), [x, z], atol=1e-9, rtol=1e-9):
                raise ModelError(f"{self.where}: {e.kind} {e.name} vector (x, z) = {v[[0, 2]].tolist()} differs from "
                                 f"the first {e.kind}'s ({x}, {z}); the design variables need a symmetric block")
            t = spec.tendon(e.name)
            value = t.stiffness[0] if e.kind == "spring" else t.damping[0]
            expected = (design.k if e.kind == "spring" else design.c) * e.share
            if not math.isclose(value, expected, rel_tol=1e-9, abs_tol=1e-12):
                raise ModelError(f"{self.where}: {e.kind} {e.name} has {'stiffness' if e.kind == 'spring' else 'damping'}"
                                 f" {value}, expected {expected} (the elements of a side share k and c equally)")
        return design

    def _read_machine(self, spec: mujoco.MjSpec, model: mujoco.MjModel) -> Machine:
        c = self.contract
        ub = spec.body(c.unbalance)
        x, y, z = (float(v) for v in ub.pos)
        return Machine(
            group_mass_kg=float(model.body_subtreemass[model.body(c.tub).id]),
            unbalance_mass_kg=float(model.body_mass[model.body(c.unbalance).id]),
            unbalance_radius_m=math.hypot(x, z),
            unbalance_angle_rad=math.atan2(z, x),
            machine_mass_kg=_numeric(spec, names.NUMERIC_MACHINE_MASS, Machine.machine_mass_kg),
            friction=_numeric(spec, names.NUMERIC_FRICTION, Machine.friction),
            unbalance_offset_m=y,
        )

    # -- writing a design and machine into a spec --------------------------------------------------
    def build_spec(self, design: Design, machine: Machine, gravity: bool = False) -> mujoco.MjSpec:
        """The model's spec with the design and machine written in (the single editing path)."""
        spec = self.spec()
        g, c = self.geometry, self.contract
        ub = spec.body(c.unbalance)
        ub.mass = machine.unbalance_mass_kg
        ub.pos = [machine.unbalance_radius_m * math.cos(machine.unbalance_angle_rad), machine.unbalance_offset_m,
                  machine.unbalance_radius_m * math.sin(machine.unbalance_angle_rad)]
        # The tub body takes whatever group mass the other group bodies leave.
        others = self._fixed_group_mass + machine.unbalance_mass_kg
        tub_mass = machine.group_mass_kg - others
        if tub_mass <= 0:
            raise ModelError(f"group_mass_kg {machine.group_mass_kg} kg is not more than the drum and unbalance "
                             f"masses it includes ({others:.4g} kg)")
        spec.body(c.tub).mass = tub_mass
        if c.cabinet_free:
            cabinet = machine.machine_mass_kg - machine.group_mass_kg
            if cabinet <= 0:
                raise ModelError(f"machine_mass_kg {machine.machine_mass_kg} must exceed group_mass_kg "
                                 f"{machine.group_mass_kg} (the cabinet's mass is the difference)")
            spec.body(c.cabinet).mass = cabinet
            for geom in c.feet + ((c.floor,) if c.floor else ()):
                spec.geom(geom).friction[0] = machine.friction

        gravity = gravity or c.needs_gravity  # a hanging 3D tub or a cabinet on feet needs its weight
        # Preload that keeps the same equilibrium under gravity: spring e carries tension
        # T_e = W share_e L_e / (zs sum(share sz)), whose x (and y) parts cancel by symmetry.
        weight = machine.group_mass_kg * GRAVITY if gravity else 0.0
        lift = design.zs * sum(e.share * e.sign_z for e in c.springs)
        if weight and lift == 0:
            raise ModelError("the springs cannot carry the group's weight (no vertical component)")
        for e in c.elements:
            is_spring = e.kind == "spring"
            x, z = (design.xs, design.zs) if is_spring else (design.xd, design.zd)
            v0 = self._vector(e.name)
            anchor_world = g.tub_sites[e.name] + np.array([e.sign_x * x, float(v0[1]), e.sign_z * z])
            spec.site(e.cabinet_site).pos = g.cabinet_mat.T @ (anchor_world - g.cabinet_pos)
            t = spec.tendon(e.name)
            length = math.sqrt(x * x + float(v0[1]) ** 2 + z * z)
            if is_spring:
                t.stiffness[0] = design.k * e.share
                tension = weight * e.share * length / lift if weight else 0.0
                rest = length - tension / (design.k * e.share)
                if rest <= 0:
                    raise ModelError(f"spring {e.name} cannot carry the group weight at k = {design.k} N/m "
                                     f"(rest length would be {rest:.4g} m)")
                t.springlength = [rest, rest]
            else:
                t.damping[0] = design.c * e.share
                t.springlength = [length, length]
        spec.option.gravity = [0.0, 0.0, -GRAVITY if gravity else 0.0]
        for name, value in ((names.NUMERIC_MACHINE_MASS, [machine.machine_mass_kg]),
                            (names.NUMERIC_FRICTION, [machine.friction]),
                            (names.NUMERIC_DESIGN, list(design.as_tuple()))):
            n = spec.numeric(name)
            if n is None:
                n = spec.add_numeric(name=name, size=len(value))
            n.data = value
        return spec

    def compile(self, design: Design | None = None, machine: Machine | None = None,
                gravity: bool = False) -> mujoco.MjModel:
        spec = self.build_spec(design or self.design, machine or self.machine, gravity)
        return spec.compile()

    def export_xml(self, design: Design | None = None, machine: Machine | None = None,
                   gravity: bool = False) -> str:
        """MJCF text of the model with the design and machine; reloading it reproduces them exactly."""
        spec = self.build_spec(design or self.design, machine or self.machine, gravity)
        return exact_xml(spec)


def names_fields():
    from twin.design import FIELDS

    return FIELDS


def _fmt(values) -> str:
    return " ".join(repr(float(v)) for v in np.atleast_1d(values))


def exact_xml(spec: mujoco.MjSpec) -> str:
    """spec.to_xml() with every value twin writes restored to full double precision.

    MuJoCo's writer keeps 6 significant digits; a design must survive the round trip bit for bit.
    """
    spec.compile()  # to_xml wants a compiled spec
    root = ET.fromstring(spec.to_xml())
    for el in root.iter("site"):
        s = spec.site(el.get("name", ""))
        if s is not None:
            el.set("pos", _fmt(s.pos))
    for el in root.iter("body"):
        b = spec.body(el.get("name", ""))
        if b is None:
            continue
        el.set("pos", _fmt(b.pos))
        inertial = el.find("inertial")
        if inertial is not None:
            inertial.set("mass", _fmt(b.mass))
    for el in root.iter("spatial"):
        t = spec.tendon(el.get("name", ""))
        if t is None:
            continue
        for attr in ("stiffness", "damping"):
            v = np.asarray(getattr(t, attr))
            el.set(attr, _fmt(v[:1] if not v[1:].any() else v))
        el.set("springlength", _fmt(t.springlength))
    for el in root.iter("numeric"):
        n = spec.numeric(el.get("name", ""))
        if n is not None:
            el.set("data", _fmt(n.data))
    opt = root.find("option")
    if opt is not None:
        opt.set("gravity", _fmt(spec.option.gravity))
    ET.indent(root, space="  ")
    return ET.tostring(root, encoding="unicode") + "\n"


def load_model(path: str | Path | None = None) -> TwinModel:
    """Load and check a model file (default: the shipped washer2d.xml, or a shipped model's name)."""
    p = resolve_model_path(path)
    if p.is_dir():
        raise ModelError(f"model path {str(p)!r} is a directory, not an MJCF file")
    try:
        xml = p.read_text()
    except FileNotFoundError:
        raise ModelError(f"model file {str(p)!r} not found") from None
    except (OSError, UnicodeDecodeError) as e:
        raise ModelError(f"cannot read model file {str(p)!r}: {_one_line(e)}") from None
    return TwinModel(xml, where=str(p))
