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
from twin.design import Design
from twin.errors import ModelError
from twin.machine import Machine

GRAVITY = 9.81  # m/s^2, used when a simulation asks for gravity
MODELS = ("washer2d",)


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


def _found(items) -> list[str]:
    return sorted(x.name for x in items if x.name and x.name != "world")


def check_contract(spec: mujoco.MjSpec, where: str) -> None:
    """Raise ModelError listing every named part that is missing, with what was found instead."""
    wanted = {
        "body": ([names.TUB_BODY, names.DRUM_BODY, names.UNBALANCE_BODY, names.CABINET_BODY], spec.body, spec.bodies),
        "joint": ([*names.TUB_JOINTS, names.DRUM_JOINT], spec.joint, spec.joints),
        "actuator": ([names.SPIN_ACTUATOR], spec.actuator, spec.actuators),
        "tendon": (list(names.ELEMENTS), spec.tendon, spec.tendons),
        "site": ([f(e) for e in names.ELEMENTS for f in (names.tub_site, names.cabinet_site)], spec.site, spec.sites),
        "sensor": (names.required_sensors(), spec.sensor, spec.sensors),
    }
    problems = []
    for kind, (expected, lookup, everything) in wanted.items():
        missing = [n for n in expected if lookup(n) is None]
        if missing:
            problems.append(f"missing {kind}(s) {', '.join(missing)} (found: {', '.join(_found(everything)) or 'none'})")
    if problems:
        raise ModelError(f"{where}: model lacks the named parts twin needs: " + "; ".join(problems))


@dataclasses.dataclass(frozen=True)
class Geometry:
    """World positions at qpos0 that a design is laid out from (the tub never rotates here)."""

    tub_sites: dict[str, np.ndarray]
    cabinet_sites: dict[str, np.ndarray]
    cabinet_pos: np.ndarray
    cabinet_mat: np.ndarray


def _geometry(model: mujoco.MjModel) -> Geometry:
    data = mujoco.MjData(model)
    mujoco.mj_kinematics(model, data)
    cab = model.body(names.CABINET_BODY).id
    return Geometry(
        tub_sites={e: data.site(names.tub_site(e)).xpos.copy() for e in names.ELEMENTS},
        cabinet_sites={e: data.site(names.cabinet_site(e)).xpos.copy() for e in names.ELEMENTS},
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
        check_contract(spec, where)
        try:
            base = spec.compile()
        except Exception as e:
            raise ModelError(f"{where}: cannot compile MJCF: {_one_line(e)}") from None
        self.geometry = _geometry(base)
        tub, ub = base.body(names.TUB_BODY).id, base.body(names.UNBALANCE_BODY).id
        # Group bodies other than the tub and the unbalance (drum, motor, ...): fixed by the XML.
        self._fixed_group_mass = float(base.body_subtreemass[tub] - base.body_mass[tub] - base.body_mass[ub])
        self.design = self._read_design(spec)
        self.machine = self._read_machine(spec, base)

    @property
    def name(self) -> str:
        return _spec_from(self.xml, self.where).modelname

    def spec(self) -> mujoco.MjSpec:
        """A fresh, independent MjSpec of the model as written."""
        return _spec_from(self.xml, self.where)

    # -- reading the model's own design and machine ------------------------------------------------
    def _vector(self, element: str) -> np.ndarray:
        return self.geometry.cabinet_sites[element] - self.geometry.tub_sites[element]

    def _read_design(self, spec: mujoco.MjSpec) -> Design:
        s1, d1 = names.SPRINGS[0], names.DAMPERS[0]
        vs, vd = self._vector(s1), self._vector(d1)
        derived = [float(spec.tendon(s1).stiffness[0]), float(spec.tendon(d1).damping[0]),
                   float(vs[0]), float(vs[2]), float(vd[0]), float(-vd[2])]
        # The design numeric keeps the exact values the sites were laid out from (a site position
        # minus a tub position is off in the last bit); the geometry wins wherever they disagree.
        declared = spec.numeric(names.NUMERIC_DESIGN)
        if declared is not None and len(declared.data) == len(derived):
            derived = [float(n) if math.isclose(n, v, rel_tol=1e-9, abs_tol=1e-12) else v
                       for n, v in zip(declared.data, derived)]
        design = Design(*derived)
        for e in names.ELEMENTS:
            sx, sz = names.ELEMENT_SIGNS[e]
            x, z = (design.xs, design.zs) if e in names.SPRINGS else (design.xd, design.zd)
            v = self._vector(e)
            if not np.allclose(v[[0, 2]], [sx * x, sz * z], atol=1e-9, rtol=1e-9):
                raise ModelError(f"{self.where}: element {e} vector {v[[0, 2]].tolist()} breaks the symmetric "
                                 f"block layout of PAPER.md section 1 (expected {[sx * x, sz * z]})")
        for e in names.SPRINGS[1:]:
            if spec.tendon(e).stiffness[0] != design.k:
                raise ModelError(f"{self.where}: springs have different stiffness; the design is symmetric")
        for e in names.DAMPERS[1:]:
            if spec.tendon(e).damping[0] != design.c:
                raise ModelError(f"{self.where}: dampers have different damping; the design is symmetric")
        return design

    def _read_machine(self, spec: mujoco.MjSpec, model: mujoco.MjModel) -> Machine:
        ub = spec.body(names.UNBALANCE_BODY)
        x, _, z = (float(v) for v in ub.pos)
        return Machine(
            group_mass_kg=float(model.body_subtreemass[model.body(names.TUB_BODY).id]),
            unbalance_mass_kg=float(model.body_mass[model.body(names.UNBALANCE_BODY).id]),
            unbalance_radius_m=math.hypot(x, z),
            unbalance_angle_rad=math.atan2(z, x),
            machine_mass_kg=_numeric(spec, names.NUMERIC_MACHINE_MASS, Machine.machine_mass_kg),
            friction=_numeric(spec, names.NUMERIC_FRICTION, Machine.friction),
        )

    # -- writing a design and machine into a spec --------------------------------------------------
    def build_spec(self, design: Design, machine: Machine, gravity: bool = False) -> mujoco.MjSpec:
        """The model's spec with the design and machine written in (the single editing path)."""
        spec = self.spec()
        g = self.geometry
        ub = spec.body(names.UNBALANCE_BODY)
        ub.mass = machine.unbalance_mass_kg
        ub.pos = [machine.unbalance_radius_m * math.cos(machine.unbalance_angle_rad), float(ub.pos[1]),
                  machine.unbalance_radius_m * math.sin(machine.unbalance_angle_rad)]
        # The tub body takes whatever group mass the other group bodies leave.
        others = self._fixed_group_mass + machine.unbalance_mass_kg
        tub_mass = machine.group_mass_kg - others
        if tub_mass <= 0:
            raise ModelError(f"group_mass_kg {machine.group_mass_kg} kg is not more than the drum and unbalance "
                             f"masses it includes ({others:.4g} kg)")
        spec.body(names.TUB_BODY).mass = tub_mass

        weight = machine.group_mass_kg * GRAVITY if gravity else 0.0
        for e in names.ELEMENTS:
            sx, sz = names.ELEMENT_SIGNS[e]
            is_spring = e in names.SPRINGS
            x, z = (design.xs, design.zs) if is_spring else (design.xd, design.zd)
            anchor_world = g.tub_sites[e] + np.array([sx * x, 0.0, sz * z])
            spec.site(names.cabinet_site(e)).pos = g.cabinet_mat.T @ (anchor_world - g.cabinet_pos)
            t = spec.tendon(e)
            length = math.hypot(x, z)
            if is_spring:
                t.stiffness[0] = design.k
                # Preload that keeps the same equilibrium under gravity: the springs carry the weight.
                tension = weight * length / (len(names.SPRINGS) * z)
                rest = length - tension / design.k
                if rest <= 0:
                    raise ModelError(f"spring {e} cannot carry the group weight at k = {design.k} N/m "
                                     f"(rest length would be {rest:.4g} m)")
                t.springlength = [rest, rest]
            else:
                t.damping[0] = design.c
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
