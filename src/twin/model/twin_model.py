"""The MJCF model: load and check it by name, apply a design and machine, compile, export exactly."""

from __future__ import annotations

import dataclasses
import math
import xml.etree.ElementTree as ET
from importlib import resources
from pathlib import Path

import mujoco
import numpy as np

from twin.core import names

from twin.model import statics
from twin.model import variables as variables_mod
from twin.model import control as control_mod
from twin.model.contract import Contract, add_sensors, resolve
from twin.core.design import PAPER_VARIABLES, Design
from twin.core.errors import InputError, ModelError
from twin.core.machine import Machine
from twin.core.units import GRAVITY  # the gravity a run switches on where the model's <option> has none

MODELS = ("washer2d", "washer3d", "washer2d_floor", "washer2d_sidemotor", "washer2d_semiactive",
          "washer2d_feedback", "washer3d_floor")
INTEGRATORS = {name: getattr(mujoco.mjtIntegrator, f"mjINT_{name.upper()}") for name in names.INTEGRATORS}
MASS_REL_TOL = 1e-9  # the compiled masses must be the requested ones to this (relative)
ANCHOR_TOL_M = 1e-9  # a compiled element vector must be the design's to this (rounding is ~1e-16 m)
REST_TOL = 1e-4  # an XML springlength this close to the drawn length means "no preload" (rounded text)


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


def _one_line(msg) -> str:
    return " ".join(str(msg).split())


@dataclasses.dataclass(frozen=True)
class Files:
    """The files a model's MJCF refers to (<include>, meshes, textures, height fields, skins), read
    from the model's folder when it loads: they travel with its text (to Dask workers, into
    checkpoints), so no reference ever resolves against the working directory."""

    folder: str = ""  # the model file's folder ("" for a model given as text: the working directory)
    includes: tuple[tuple[str, bytes], ...] = ()  # file attribute as written -> content
    assets: tuple[tuple[str, bytes], ...] = ()  # name as MuJoCo looks it up (its asset dir + file) -> content


ASSET_DIRS = {"meshes": "meshdir", "hfields": "meshdir", "skins": "meshdir", "textures": "texturedir"}
ASSET_KINDS = {"meshes": "mesh", "hfields": "hfield", "skins": "skin", "textures": "texture"}


def read_files(path: Path, xml: str) -> Files:
    """Every file the model at path refers to, read from its folder (ModelError naming a missing one)."""
    folder = path.resolve().parent
    includes: dict[str, bytes] = {}

    def read(name: str, what: str) -> bytes:
        p = Path(name) if Path(name).is_absolute() else folder / name
        try:
            return p.read_bytes()
        except OSError:
            raise ModelError(f"{path}: {what} file {name!r} not found (looked in the model's folder "
                             f"{str(folder)!r})") from None

    def scan(text: str) -> None:
        try:
            root = ET.fromstring(text)
        except ET.ParseError:
            return  # MuJoCo's parser reports it
        for inc in root.iter("include"):
            name = inc.get("file")
            if name and name not in includes:
                includes[name] = read(name, "<include>")
                scan(includes[name].decode("utf-8-sig", errors="replace"))

    scan(xml)
    spec = spec_from(xml, str(path), Files(str(folder), tuple(includes.items())), compile_assets=False)
    assets: dict[str, bytes] = {}
    for kind, attr in ASSET_DIRS.items():
        base = getattr(spec, attr) or ""
        for item in getattr(spec, kind):
            names = [item.file] + [f for f in getattr(item, "cubefiles", []) if f]
            for f in (n for n in names if n):
                key = f if Path(f).is_absolute() else str(Path(base) / f) if base else f
                if key not in assets:
                    assets[key] = read(key, f"{ASSET_KINDS[kind]} {item.name or '(unnamed)'}")
    return Files(str(folder), tuple(includes.items()), tuple(assets.items()))


def spec_from(xml: str, where: str, files: Files | None = None, compile_assets: bool = True) -> mujoco.MjSpec:
    """A spec of MJCF text, its references taken from files (and its folder, never the working directory)."""
    files = files or Files()
    try:
        spec = mujoco.MjSpec.from_string(xml, include=dict(files.includes) or None,
                                         assets=dict(files.assets) if compile_assets and files.assets else None)
    except Exception as e:  # mujoco raises ValueError with the parser's message
        raise ModelError(f"{where}: cannot parse MJCF: {_one_line(e)}") from None
    if files.folder:
        spec.modelfiledir = files.folder + "/"
    _name_bodies(spec)
    return spec


def _name_bodies(spec: mujoco.MjSpec) -> None:
    """Give every unnamed body a name of twin's (twin_body_N, N its place in the tree): twin reads
    each group body's mass and acceleration by name. Other unnamed parts stay unnamed."""
    taken = {b.name for b in spec.bodies}
    for i, b in enumerate(spec.bodies):
        if not b.name and b != spec.worldbody:
            name = f"twin_body_{i}"
            while name in taken:
                name += "_"
            b.name = name
            taken.add(name)


def integrator_name(value: int) -> str:
    for name, v in INTEGRATORS.items():
        if int(v) == int(value):
            return name
    return str(value)


@dataclasses.dataclass(frozen=True)
class AnchorFrame:
    """Where an anchor site lives: how a world position maps onto what the spec and the compiled model
    hold (a site may sit in a bracket body, a moved or rotated body, or a <frame>): each holds the
    site's pos as origin + axes @ pos in the world at qpos0."""

    spec_origin: np.ndarray  # the spec pos's frame (its <frame>, else its body) in the world
    spec_axes: np.ndarray  # that frame's world rotation (columns: its axes)
    body_origin: np.ndarray  # the site's body in the world (the compiled model holds pos in its frame)
    body_axes: np.ndarray
    frame_in_body: tuple[np.ndarray, np.ndarray] | None = None  # a <frame>'s pos and rotation (9) in its body

    def spec_pos_for(self, world: np.ndarray) -> np.ndarray:
        if self.spec_axes is self.body_axes:  # no <frame>: the same arithmetic as the compiled model's
            return self.body_pos_for(world)
        return np.linalg.solve(self.spec_axes, world - self.spec_origin)

    def body_pos_for(self, world: np.ndarray) -> np.ndarray:
        if self.frame_in_body is not None:  # the compiler's own arithmetic on the spec's pos: bit for bit
            pos, mat = self.frame_in_body
            out = np.zeros(3)
            mujoco.mju_mulMatVec3(out, mat, self.spec_pos_for(world))
            return pos + out
        return self.body_axes.T @ (world - self.body_origin)


@dataclasses.dataclass(frozen=True)
class Geometry:
    """World positions at qpos0 that a design is laid out from."""

    tub_sites: dict[str, np.ndarray]
    cabinet_sites: dict[str, np.ndarray]
    anchors: dict[str, AnchorFrame]  # by cabinet site name, for the sites a design may move
    cabinet_pos: np.ndarray
    cabinet_mat: np.ndarray
    tub_pos: np.ndarray
    tub_quat: np.ndarray  # world orientation of the tub body

    def vectors(self) -> dict[str, np.ndarray]:
        """Each element's vector from its tub site to its cabinet anchor, as drawn."""
        return {e: self.cabinet_sites[e] - self.tub_sites[e] for e in self.tub_sites}

    @property
    def tilt(self) -> float | None:
        """The tub's drawn tilt about x (rad, front up > 0), None when it is turned about another axis too."""
        w, x, y, z = self.tub_quat
        if abs(y) > 1e-12 or abs(z) > 1e-12:
            return None
        return 2.0 * math.atan2(x, w)


def rot_x(angle: float) -> np.ndarray:
    """The rotation matrix about x by angle (rad)."""
    c, s = math.cos(angle), math.sin(angle)
    return np.array([[1.0, 0.0, 0.0], [0.0, c, -s], [0.0, s, c]])


def _quat_x(angle: float) -> np.ndarray:
    return np.array([math.cos(angle / 2), math.sin(angle / 2), 0.0, 0.0])


@dataclasses.dataclass(frozen=True)
class ModelOptions:
    """The model's own <option> values a run uses unless SimOptions overrides them."""

    timestep_s: float
    integrator: str
    gravity: tuple[float, float, float]

    @property
    def gravity_on(self) -> bool:
        return any(g != 0 for g in self.gravity)


@dataclasses.dataclass
class Edits:
    """What a design and machine write into the model, by element name (TwinModel.edits)."""

    tendons: dict[tuple[str, str], float] = dataclasses.field(default_factory=dict)  # (tendon, attr)
    joints: dict[tuple[str, str], float] = dataclasses.field(default_factory=dict)  # (joint, attr)
    body_mass: dict[str, float] = dataclasses.field(default_factory=dict)
    body_pos: dict[str, list[float]] = dataclasses.field(default_factory=dict)
    site_pos: dict[str, np.ndarray] = dataclasses.field(default_factory=dict)  # as the spec holds it
    site_body_pos: dict[str, np.ndarray] = dataclasses.field(default_factory=dict)  # in its body's frame
    vectors: dict[str, np.ndarray] = dataclasses.field(default_factory=dict)  # element: tub site -> anchor, world
    body_quat: dict[str, np.ndarray] = dataclasses.field(default_factory=dict)  # the tub's, where a tilt turns it
    geom_friction: dict[str, float] = dataclasses.field(default_factory=dict)  # sliding friction
    numerics: dict[str, list[float]] = dataclasses.field(default_factory=dict)
    drive: tuple[bool, float, float] = (False, 0.0, 0.0)  # the spin actuator's forcelimited, forcerange
    # controlled dampers' actuators: (c_high - c_low in N s/m, tau_s in s), by actuator name
    semiactive: dict[str, tuple[float, float]] = dataclasses.field(default_factory=dict)


def _site_xpos(model: mujoco.MjModel, sites: list[str]) -> tuple[mujoco.MjData, np.ndarray]:
    data = mujoco.MjData(model)
    mujoco.mj_kinematics(model, data)
    return data, np.array([data.site(s).xpos for s in sites]).reshape(len(sites), 3)


def _geometry(spec: mujoco.MjSpec, model: mujoco.MjModel, c: Contract, where: str) -> Geometry:
    """The drawn positions, and the frame of every anchor site an anchor variable may move: its body's
    pose at qpos0, and for a site in a <frame>, the frame's, found by moving the site's spec pos one
    unit along each axis and compiling (nested frames and angle conventions are the compiler's to
    resolve, not twin's)."""
    data = mujoco.MjData(model)
    mujoco.mj_kinematics(model, data)
    moved = {t.element for v in c.variables for t in v.targets if t.attr in variables_mod.ANCHORS}
    if any(t.kind == "tilt" for v in c.variables for t in v.targets):  # a tilt moves every anchor
        moved = {e.name for e in c.elements}
    sites = sorted({e.cabinet_site for e in c.elements if e.name in moved})
    anchors = {}
    if sites:
        framed = [s for s in sites if spec.site(s).frame is not None]
        pos0 = {s: np.array(spec.site(s).pos, float) for s in framed}
        axes = {s: np.zeros((3, 3)) for s in framed}
        for i in range(3 if framed else 0):  # a site in a <frame>: its frame found by moving it
            for s in framed:
                spec.site(s).pos = pos0[s] + np.eye(3)[i]
            try:
                _, xpos = _site_xpos(spec.compile(), framed)
            except Exception as e:
                raise ModelError(f"{where}: cannot compile MJCF with an anchor moved: {_one_line(e)}") from None
            for k, s in enumerate(framed):
                axes[s][:, i] = xpos[k] - data.site(s).xpos
            for s in framed:
                spec.site(s).pos = pos0[s]
        for s in sites:
            b = int(model.site_bodyid[model.site(s).id])
            body_origin, body_axes = data.xpos[b].copy(), data.xmat[b].reshape(3, 3).copy()
            if s in framed:
                origin = data.site(s).xpos - axes[s] @ pos0[s]
                site, in_body = spec.site(s), None
                if (site.frame.frame is None and site.alt.type == mujoco.mjtOrientation.mjORIENTATION_QUAT
                        and np.array_equal(site.quat, [1, 0, 0, 0])):  # the site's compiled quat is its frame's
                    mat = np.zeros(9)
                    mujoco.mju_quat2Mat(mat, model.site_quat[model.site(s).id])
                    in_body = (np.array(site.frame.pos, float), mat)
                anchors[s] = AnchorFrame(origin, axes[s], body_origin, body_axes, in_body)
            else:
                anchors[s] = AnchorFrame(body_origin, body_axes, body_origin, body_axes)
    cab, tub = model.body(c.cabinet).id, model.body(c.tub).id
    return Geometry(
        tub_sites={e.name: data.site(e.tub_site).xpos.copy() for e in c.elements},
        cabinet_sites={e.name: data.site(e.cabinet_site).xpos.copy() for e in c.elements},
        anchors=anchors,
        cabinet_pos=data.xpos[cab].copy(),
        cabinet_mat=data.xmat[cab].reshape(3, 3).copy(),
        tub_pos=data.xpos[tub].copy(),
        tub_quat=data.xquat[tub].copy(),
    )


def _numeric(spec: mujoco.MjSpec, name: str, default: float) -> float:
    n = spec.numeric(name)
    return float(n.data[0]) if n is not None and len(n.data) else default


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
            raise ModelError(f"{where}: cannot compile MJCF: {_one_line(e)}") from None
        self.geometry = _geometry(spec, base, contract, where)
        self._check_anchor_sharing(contract)
        self._check_dead_bands(spec, contract)
        if contract.rest_length == "equilibrium":
            self._check_rest_lengths(contract)
        self.contract = self._settle_variables(spec, contract)
        c = self.contract
        tub, ub = base.body(c.tub).id, base.body(c.unbalance).id
        # Group bodies other than the tub and the unbalance (drum, motor, ...): their mass comes from
        # the XML (or a mass variable); the tub body takes what the machine's group mass leaves.
        self._fixed_group_mass = float(base.body_subtreemass[tub] - base.body_mass[tub] - base.body_mass[ub])
        self._base_masses = {b.name: float(spec.body(b.name).mass) for b in spec.bodies if b.name}
        # a controlled damper's off state is its own damping, as the XML draws it (or a variable sets it)
        self._damping_xml = {d: float(base.tendon_damping[base.tendon(d).id])
                             for d in (c.control.dampers if c.control else ())}
        self.machine = self._read_machine(spec, base)
        a = base.actuator(c.spin_actuator).id
        self._drive_gear = float(base.actuator_gear[a, 0])
        self._drive_xml = (bool(base.actuator_forcelimited[a]), *(float(v) for v in base.actuator_forcerange[a]))
        o = spec.option
        self.options = ModelOptions(float(o.timestep), integrator_name(o.integrator),
                                    tuple(float(g) for g in o.gravity))

    def _check_rest_lengths(self, c: Contract) -> None:
        """In equilibrium mode twin sets the rest lengths: one written in the XML must mean the same
        (the drawn length, rounded), else it would be silently replaced."""
        plain = spec_from(self.xml, self.where, self.files)
        vectors = self.geometry.vectors()
        bad = []
        for e in c.elements:
            lo, hi = (float(x) for x in plain.tendon(e.name).springlength)
            drawn = statics.length_of(vectors[e.name])
            if lo >= 0 and (abs(lo - drawn) > REST_TOL * drawn or abs(hi - drawn) > REST_TOL * drawn):
                bad.append(f"{e.name} springlength {lo:g} (drawn length {drawn:.6g} m)")
        if bad:
            raise ModelError(f"{self.where}: twin:rest_length equilibrium sets the springs' rest lengths from the drawn "
                             f"pose, but the XML gives others: {'; '.join(bad)}; remove springlength, or declare "
                             "<text name=\"twin:rest_length\" data=\"xml\"/> to run the XML's preload")

    def _check_anchor_sharing(self, c: Contract) -> None:
        """An anchor site two elements share moves for both: a variable that moves it for only one of
        them cannot be written (it would move the other too)."""
        driven = {}
        for v in c.variables:
            for t in v.targets:
                if t.attr in variables_mod.ANCHORS:
                    driven.setdefault(t.element, set()).add((v.name, t.attr, t.factor))
        by_site = {}
        for e in c.elements:
            by_site.setdefault(e.cabinet_site, []).append(e.name)
        bad = []
        for site, users in by_site.items():
            moves = [driven.get(u, set()) for u in users]
            if len(users) > 1 and any(moves) and any(m != moves[0] for m in moves):
                how = "; ".join(f"{u} by {', '.join(sorted(f'{n} ({a})' for n, a, _ in m)) or 'nothing'}"
                                for u, m in zip(users, moves))
                bad.append(f"anchor site {site!r} is shared by {', '.join(users)}, whose anchors are moved "
                           f"differently ({how})")
        if bad:
            raise ModelError(f"{self.where}: " + "; ".join(bad) + ": give each element its own anchor site, or "
                             "drive every element on the site with the same variables")

    def _check_dead_bands(self, spec: mujoco.MjSpec, c: Contract) -> None:
        """A springlength variable writes one rest length; a dead band (two lengths) would collapse."""
        bad = []
        for v in c.variables:
            for t in v.targets:
                if t.attr == "springlength":
                    lo, hi = (float(x) for x in spec.tendon(t.element).springlength)
                    if hi > lo >= 0:
                        bad.append(f"variable {v.name!r} sets {t.element}.springlength, whose XML springlength "
                                   f"\"{lo:g} {hi:g}\" is a dead band; one value would collapse it to [{lo:g}, {lo:g}]")
        if bad:
            raise ModelError(f"{self.where}: " + "; ".join(bad) + ": drive a tendon with one springlength, or "
                             "leave the dead band out of the design")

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
        control_mod.add_actuators(spec, self.contract.control, self._damping_xml)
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

    def check_space(self, space, machine: Machine) -> None:
        """InputError, before any run, when a design space holds a design this machine cannot run: each
        gene at each end of its range with the others at the base design, and every gene at its low and
        at its high end together (mass variables add up against the group mass)."""
        genes = [g for g in space.genes if g.name in self.variable_names]
        ends = [(g.name, g.levels if g.levels is not None else (g.low, g.high)) for g in genes]
        trials = [(f"{n} = {v:g}", {n: v}) for n, vs in ends for v in (min(vs), max(vs))]
        for side, pick in (("low", min), ("high", max)):
            if len(ends) > 1:
                trials.append((f"every gene at its {side} end", {n: pick(vs) for n, vs in ends}))
        base = space.base
        for what, values in trials:
            design = Design.of(self.variable_names, [values.get(n, base[n]) for n in self.variable_names])
            try:
                self.edits(design, machine)
            except InputError as e:
                raise InputError(f"the design space holds designs this machine cannot run ({what}): {e}") from None
    def control_values(self, design: Design) -> dict[str, float]:
        """The law's parameters with a design: its control variables' values, the rest as the XML gives."""
        law = self.contract.control
        values = law.values if law is not None else {}
        for v in self.variables:
            for t in v.targets:
                if t.kind == variables_mod.CONTROL:
                    values[t.attr] = t.factor * design[v.name]
        return values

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

    def _read_machine(self, spec: mujoco.MjSpec, model: mujoco.MjModel) -> Machine:
        c = self.contract
        data = mujoco.MjData(model)
        mujoco.mj_kinematics(model, data)
        x, y, z = self._unbalance_in_drum(model, data)
        return Machine(
            group_mass_kg=float(model.body_subtreemass[model.body(c.tub).id]),
            unbalance_mass_kg=float(model.body_mass[model.body(c.unbalance).id]),
            unbalance_radius_m=math.hypot(x, z),
            unbalance_angle_rad=math.atan2(z, x),
            machine_mass_kg=_numeric(spec, names.NUMERIC_MACHINE_MASS, Machine.machine_mass_kg),
            friction=_numeric(spec, names.NUMERIC_FRICTION, Machine.friction),
            unbalance_offset_m=y,
            motor_torque_limit_Nm=_torque_limit(model, c.spin_actuator),
        )

    def _unbalance_in_drum(self, model: mujoco.MjModel, data: mujoco.MjData) -> np.ndarray:
        """The unbalance's centre of mass in the drum body's frame (its hinge runs along y), from the
        body tree's local poses (exact for an unbalance body placed directly on the drum)."""
        drum = model.jnt_bodyid[model.joint(self.contract.drum_joint).id]
        b = model.body(self.contract.unbalance).id
        point = model.body_ipos[b].copy()
        if np.any(point):
            point = _rotate(model.body_quat[b], point)
        point = model.body_pos[b] + point
        while model.body_parentid[b] != drum:
            b = int(model.body_parentid[b])
            if b == 0:  # not below the drum (the contract checks it turns with it): world frame
                return data.xmat[drum].reshape(3, 3).T @ (data.xipos[model.body(self.contract.unbalance).id]
                                                          - data.xpos[drum])
            point = model.body_pos[b] + _rotate(model.body_quat[b], point)
        return point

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

        The one source of what a design changes: build_spec writes these into a spec, twin.sim.engine
        into a compiled model. Equilibrium-mode rest lengths under gravity come later (carry_weight).
        """
        self.check_design(design)
        g, c = self.geometry, self.contract
        e = Edits()
        e.body_mass[c.unbalance] = machine.unbalance_mass_kg
        e.body_pos[c.unbalance] = [machine.unbalance_radius_m * math.cos(machine.unbalance_angle_rad),
                                   machine.unbalance_offset_m,
                                   machine.unbalance_radius_m * math.sin(machine.unbalance_angle_rad)]
        pairs, vectors = variables_mod.assignments(c.variables, design, self.geometry.vectors())
        tilt = None
        for t, x in pairs:
            if t.kind == "body":
                e.body_mass[t.element] = x
            elif t.kind == variables_mod.CONTROL:
                pass  # the law's numerics, below
            elif t.kind == "tilt":
                tilt = x
            else:
                (e.tendons if t.kind == "tendon" else e.joints)[t.element, t.attr] = x
        moved = {t.element for v in c.variables for t in v.targets if t.attr in variables_mod.ANCHORS}
        tub_sites = g.tub_sites
        if tilt is not None:  # the tub turns about x through its centre; each anchor follows its attachment
            turn = rot_x(tilt - g.tilt)
            tub_sites = {k: g.tub_pos + turn @ (p - g.tub_pos) for k, p in g.tub_sites.items()}
            moved = {el.name for el in c.elements}
            q = np.empty(4)
            mujoco.mju_mulQuat(q, _quat_x(tilt - g.tilt), g.tub_quat)
            e.body_quat[c.tub] = q / np.linalg.norm(q)
        placed = {}
        for el in c.elements:
            if el.name not in moved:
                continue
            anchor_world = tub_sites[el.name] + vectors[el.name]
            site = el.cabinet_site
            if site in placed and np.abs(placed[site][1] - anchor_world).max() > 1e-12:
                raise InputError(f"this design puts anchor site {site!r}, shared by {placed[site][0]} and "
                                 f"{el.name}, in two places")
            placed[site] = (el.name, anchor_world)
            frame = g.anchors[site]
            e.site_pos[site] = frame.spec_pos_for(anchor_world)
            e.site_body_pos[site] = frame.body_pos_for(anchor_world)
        e.vectors = vectors
        # The tub body takes whatever group mass the other group bodies leave.
        shifted = sum(e.body_mass[t.element] - self._base_masses[t.element]
                      for v in c.variables for t in v.targets if t.kind == "body")
        others = self._fixed_group_mass + shifted + machine.unbalance_mass_kg
        tub_mass = machine.group_mass_kg - others
        if tub_mass <= 0:
            raise InputError(f"group_mass_kg {machine.group_mass_kg} kg is not more than the drum and unbalance "
                             f"masses it includes ({others:.4g} kg)")
        e.body_mass[c.tub] = tub_mass
        if c.cabinet_free:
            e.body_mass[c.cabinet] = machine.machine_mass_kg - machine.group_mass_kg
            for geom in c.feet + ((c.floor,) if c.floor else ()):
                e.geom_friction[geom] = machine.friction
        for el in c.elements:
            length = statics.length_of(vectors[el.name])
            if not length > 1e-9:
                raise InputError(f"element {el.name} has zero length in this design")
            if c.rest_length == "equilibrium":  # the drawn pose, preload added in compile() under gravity
                e.tendons[el.name, "springlength"] = length
        if machine.torque_limited:
            limit = machine.motor_torque_limit_Nm / abs(self._drive_gear)
            limited, lo, hi = self._drive_xml
            if limited and min(-lo, hi) > 0:  # the XML's range, asymmetric or not, scaled to the machine's limit
                scale = limit / min(-lo, hi)
                e.drive = (True, lo * scale if scale != 1 else lo, hi * scale if scale != 1 else hi)
            else:
                e.drive = (True, -limit, limit)
        else:  # the drive as the XML draws it
            e.drive = self._drive_xml
        e.numerics = {names.NUMERIC_MACHINE_MASS: [machine.machine_mass_kg], names.NUMERIC_FRICTION: [machine.friction],
                      names.NUMERIC_DESIGN: list(design.as_tuple())}
        law = c.control
        if law is not None:
            values = self.control_values(design)
            e.numerics |= {control_mod.PREFIX + k: [x] for k, x in values.items()}
            for d in law.dampers:
                c_low = e.tendons.get((d, "damping"), self._damping_xml[d])
                e.semiactive[law.actuator(d)] = (values["c_high"] - c_low, values["tau_s"])
        return e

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
        for (name, attr), x in e.tendons.items():
            variables_mod.set_attribute(spec, "tendon", name, attr, x)
        for (name, attr), x in e.joints.items():
            variables_mod.set_attribute(spec, "joint", name, attr, x)
        for name, mass in e.body_mass.items():
            spec.body(name).mass = mass
        for name, pos in e.body_pos.items():
            spec.body(name).pos = pos
        for name, quat in e.body_quat.items():
            spec.body(name).alt.type = mujoco.mjtOrientation.mjORIENTATION_QUAT
            spec.body(name).quat = list(quat)
        for name, pos in e.site_pos.items():
            spec.site(name).pos = pos
        for name, friction in e.geom_friction.items():
            spec.geom(name).friction[0] = friction
        for name, (dc, tau_s) in e.semiactive.items():
            control_mod.set_actuator(spec.actuator(name), dc, tau_s)
        if machine.torque_limited:  # MuJoCo clips the drive's force: a profile it cannot follow is reported
            a = spec.actuator(self.contract.spin_actuator)
            a.forcelimited = mujoco.mjtLimited.mjLIMITED_TRUE
            a.forcerange = list(e.drive[1:])
        spec.option.gravity = self.gravity_vector(gravity)
        if timestep_s is not None:
            spec.option.timestep = timestep_s
        if integrator is not None:
            if integrator not in INTEGRATORS:
                raise InputError(f"unknown integrator {integrator!r}; expected one of {', '.join(INTEGRATORS)}")
            spec.option.integrator = INTEGRATORS[integrator]
        for name, value in e.numerics.items():
            n = spec.numeric(name)
            if n is None:
                n = spec.add_numeric(name=name, size=len(value))
            n.size = len(value)
            n.data = value
        return spec, e

    def build(self, design: Design | None, machine: Machine | None, gravity: bool | None,
               timestep_s: float | None = None, integrator: str | None = None, trim=None):
        """(spec, model) of a design and machine, checked; trim(spec), if given, edits the spec before it
        compiles (twin.sim.engine leaves out parts its runs do not need). The spec keeps the drawn lengths of
        equilibrium-mode springs (export_xml notes the rest lengths that ran)."""
        design = self.design if design is None else design
        machine = machine or self.machine
        spec, edits = self._spec_edits(design, machine, gravity, timestep_s, integrator)
        if trim is not None:
            trim(spec)
        try:
            model = spec.compile()
        except Exception as e:
            raise ModelError(f"{self.where}: cannot compile MJCF with this design: {_one_line(e)}") from None
        self._check_options(model, gravity, timestep_s, integrator)
        if self.contract.rest_length == "equilibrium" and np.any(model.opt.gravity):
            self.carry_weight(model)
        self.check_compiled(spec, model, machine, edits=edits)
        return spec, model

    def _check_options(self, model: mujoco.MjModel, gravity: bool | None, timestep_s: float | None,
                       integrator: str | None) -> None:
        """The compiled <option> must be what the run asked for (a mismatch is a bug in twin)."""
        want = {"gravity": tuple(float(x) for x in self.gravity_vector(gravity)),
                "timestep": float(self.options.timestep_s if timestep_s is None else timestep_s),
                "integrator": self.options.integrator if integrator is None else integrator}
        got = {"gravity": tuple(float(x) for x in model.opt.gravity), "timestep": float(model.opt.timestep),
               "integrator": integrator_name(model.opt.integrator)}
        bad = [f"{k} {got[k]} instead of {want[k]}" for k in want if got[k] != want[k]]
        if bad:
            raise ModelError(f"{self.where}: the compiled model does not run the requested options ({', '.join(bad)}); "
                             "this is a bug in twin")

    def _ids(self, model: mujoco.MjModel):
        c = self.contract
        tub = model.body(c.tub).id
        group = [model.body(b).id for b in c.group_bodies]
        drum = int(model.jnt_bodyid[model.joint(c.drum_joint).id])
        return tub, group, model.body(c.unbalance).id, drum

    def carry_weight(self, model: mujoco.MjModel, data: mujoco.MjData | None = None) -> None:
        """Shorten the springs so they hold the group's weight at the drawn pose (equilibrium mode)."""
        tub, group, ub, drum = self._ids(model)
        springs = [model.tendon(e.name).id for e in self.contract.elements
                   if model.tendon_stiffness[model.tendon(e.name).id] > 0]
        if not springs:
            raise ModelError(f"{self.where}: no spring to carry the group's weight")
        tensions = statics.weight_tensions(model, springs, statics.tub_dofs(model, tub), group, ub, drum,
                                           np.asarray(model.opt.gravity), data)
        for i, tension in zip(springs, tensions):
            length = float(model.tendon_lengthspring[i][1])
            k2, k3 = (float(x) for x in model.tendon_stiffnesspoly[i])
            rest = statics.rest_length(length, float(tension), float(model.tendon_stiffness[i]), k2, k3)
            if not rest > 0:
                raise InputError(f"spring {model.tendon(i).name} cannot carry the group's weight at this stiffness "
                                 f"(its rest length would be {rest:.4g} m)")
            model.tendon_lengthspring[i] = [rest, rest]

    def check_compiled(self, spec: mujoco.MjSpec, model: mujoco.MjModel, machine: Machine,
                        data: mujoco.MjData | None = None, edits: Edits | None = None) -> None:
        """The masses and unbalance that run must be the machine's, or a ModelError that says why not;
        with edits, every value the design and machine wrote must be in the compiled model (_check_edits).

        data: a scratch MjData of the model's sizes to use (reset here), else a new one.
        """
        c = self.contract
        tub, _, ub, _ = self._ids(model)
        data = statics.scratch(model, data)
        mujoco.mj_kinematics(model, data)
        x, y, z = self._unbalance_in_drum(model, data)
        got = {"group_mass_kg": float(model.body_subtreemass[tub]), "unbalance_mass_kg": float(model.body_mass[ub]),
               "unbalance_radius_m": math.hypot(x, z), "unbalance_offset_m": float(y)}
        want = {k: getattr(machine, k) for k in got}
        if c.cabinet_free:
            cab = model.body(c.cabinet).id
            inside = _inside(model, tub, cab)
            got["machine_mass_kg"] = float(model.body_subtreemass[cab]) + (0.0 if inside else float(model.body_subtreemass[tub]))
            want["machine_mass_kg"] = machine.machine_mass_kg
        bad = [k for k in got if not math.isclose(got[k], want[k], rel_tol=MASS_REL_TOL, abs_tol=1e-12)]
        if got["unbalance_radius_m"] > 0 and not bad:
            err = math.remainder(math.atan2(z, x) - machine.unbalance_angle_rad, 2 * math.pi)
            if abs(err) > 1e-9:
                bad.append("unbalance_angle_rad")
                got["unbalance_angle_rad"], want["unbalance_angle_rad"] = math.atan2(z, x), machine.unbalance_angle_rad
        if edits is not None and not bad:
            self._check_edits(model, data, edits)
        if bad:
            listing = ", ".join(f"{k} {got[k]:.6g} instead of {want[k]:.6g}" for k in bad)
            why = ("<compiler inertiafromgeom=\"true\"> makes MuJoCo compute every mass from the geoms; use "
                   "inertiafromgeom=\"auto\" or \"false\" with <inertial> elements"
                   if spec.compiler.inertiafromgeom == mujoco.mjtInertiaFromGeom.mjINERTIAFROMGEOM_TRUE
                   else "check the unbalance body's <inertial pos> and the compiler's mass settings")
            raise ModelError(f"{self.where}: the compiled model does not run the requested machine ({listing}): {why}")

    def _check_edits(self, model: mujoco.MjModel, data: mujoco.MjData, e: Edits) -> None:
        """Read back from the compiled model (kinematics at qpos0 in data) what the edits asked for:
        each element's world vector from its tub site to its anchor, the tendons' and joints' values,
        the body masses, friction and the drive. A difference is a bug in twin: it stops the run."""
        bad = []

        def differ(got, want, tol=1e-12):
            got, want = np.asarray(got, float), np.asarray(want, float)
            return got.shape != want.shape or not np.allclose(got, want, rtol=tol, atol=tol)

        for el in self.contract.elements:
            want = e.vectors.get(el.name)
            if want is None:
                continue
            got = data.site(el.cabinet_site).xpos - data.site(el.tub_site).xpos
            if np.abs(got - want).max() > ANCHOR_TOL_M:
                bad.append(f"{el.name} vector {np.round(got, 6).tolist()} m instead of {np.round(want, 6).tolist()}")
        for (name, attr), x in e.tendons.items():
            i = model.tendon(name).id
            if attr == "springlength":
                if self.contract.rest_length == "equilibrium" and np.any(model.opt.gravity):
                    continue  # _carry_weight set the lengths that carry the weight
                got = model.tendon_lengthspring[i]
                x = [x, x]
            else:
                got = getattr(model, f"tendon_{attr}")[i]
            if differ(got, x):
                bad.append(f"tendon {name} {attr} {np.asarray(got).tolist()} instead of {x}")
        for (name, attr), x in e.joints.items():
            j = model.joint(name).id
            got = model.jnt_stiffness[j] if attr == "stiffness" else getattr(model, f"dof_{attr}")[
                np.flatnonzero(model.dof_jntid == j)]
            if differ(np.atleast_1d(got), np.full(np.size(got), x)):
                bad.append(f"joint {name} {attr} {np.asarray(got).tolist()} instead of {x}")
        for name, mass in e.body_mass.items():
            if differ(model.body(name).mass[0], mass):
                bad.append(f"body {name} mass {float(model.body(name).mass[0])!r} instead of {mass!r}")
        for name, friction in e.geom_friction.items():
            if differ(model.geom(name).friction[0], friction):
                bad.append(f"geom {name} friction {float(model.geom(name).friction[0])!r} instead of {friction!r}")
        a = model.actuator(self.contract.spin_actuator).id
        got_drive = (bool(model.actuator_forcelimited[a]), *(float(v) for v in model.actuator_forcerange[a]))
        if got_drive[0] != e.drive[0] or (e.drive[0] and differ(got_drive[1:], e.drive[1:])):
            bad.append(f"drive forcelimited/forcerange {got_drive} instead of {tuple(e.drive)}")
        if bad:
            raise ModelError(f"{self.where}: the compiled model does not hold what twin wrote ({'; '.join(bad)}); "
                             "this is a bug in twin, not a result")

    def compile(self, design: Design | None = None, machine: Machine | None = None,
                gravity: bool | None = None, timestep_s: float | None = None,
                integrator: str | None = None) -> mujoco.MjModel:
        """The MjModel of a design and machine (None: the model's own), checked after compiling."""
        return self.build(design, machine, gravity, timestep_s, integrator)[1]

    def rest_pose(self, model: mujoco.MjModel, data: mujoco.MjData | None = None) -> np.ndarray | None:
        """qpos where the group rests in a compiled model, or None when the drawn pose already does
        (always in equilibrium mode). twin.model.statics explains how it is found; data: a scratch MjData."""
        if self.contract.rest_length == "equilibrium":
            return None
        tub, group, ub, drum = self._ids(model)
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


def _tilts(c: Contract) -> bool:
    """Whether a design variable of the contract tilts the tub."""
    return any(t.kind == "tilt" for v in c.variables for t in v.targets)


def _inside(model: mujoco.MjModel, body: int, root: int) -> bool:
    """Whether body lies in root's subtree."""
    while body > 0:
        if body == root:
            return True
        body = int(model.body_parentid[body])
    return False


def _torque_limit(model: mujoco.MjModel, actuator: str) -> float:
    """The drive's torque limit on the drum (N m): the spin actuator's forcerange times its gear
    (the smaller side of an asymmetric range); inf where the force is not limited."""
    a = model.actuator(actuator)
    if not model.actuator_forcelimited[a.id]:
        return math.inf
    lo, hi = (float(v) for v in model.actuator_forcerange[a.id])
    limit = min(-lo, hi) * abs(float(a.gear[0]))
    if not limit > 0:
        raise ModelError(f"actuator {actuator!r}: forcerange {lo:g} {hi:g} leaves the drive no torque to turn the drum")
    return limit


def _rotate(quat: np.ndarray, v: np.ndarray) -> np.ndarray:
    out = np.empty(3)
    mujoco.mju_rotVecQuat(out, np.asarray(v, float), np.asarray(quat, float))
    return out


def _fmt(values) -> str:
    return " ".join(repr(float(v)) for v in np.atleast_1d(values))


def _paired(elements, items, what: str):
    """(XML element, spec object) pairs in document order, checked to be the same parts."""
    elements, items = list(elements), list(items)
    if len(elements) != len(items) or any(el.get("name", "") != x.name for el, x in zip(elements, items)):
        raise ModelError(f"the export's {what}s do not line up with the model's ({len(elements)} written, "
                         f"{len(items)} in the model); this is a bug in twin")
    return zip(elements, items)


def _place(el: ET.Element, obj, degree: bool) -> None:
    """An element's pos and orientation at full precision, as the spec holds them (MuJoCo's writer
    rounds its quaternions to 6 digits); angles in radians, as the writer's compiler says."""
    el.set("pos", _fmt(obj.pos))
    kind = obj.alt.type
    O = mujoco.mjtOrientation
    for attr in ("quat", "euler", "axisangle", "xyaxes", "zaxis"):
        el.attrib.pop(attr, None)
    if kind == O.mjORIENTATION_QUAT:
        if not np.array_equal(obj.quat, [1, 0, 0, 0]):
            el.set("quat", _fmt(obj.quat))
    elif kind == O.mjORIENTATION_EULER:
        el.set("euler", _fmt(np.asarray(obj.alt.euler) / 180 * np.pi if degree else obj.alt.euler))
    elif kind == O.mjORIENTATION_AXISANGLE:
        a = np.array(obj.alt.axisangle, float)
        if degree:
            a[3] = a[3] / 180 * np.pi
        el.set("axisangle", _fmt(a))
    elif kind == O.mjORIENTATION_XYAXES:
        el.set("xyaxes", _fmt(obj.alt.xyaxes))
    else:
        el.set("zaxis", _fmt(obj.alt.zaxis))


def exact_xml(spec: mujoco.MjSpec, note: str | None = None, folder: str = "") -> str:
    """spec.to_xml() with every value twin writes restored to full double precision.

    MuJoCo's writer keeps 6 significant digits; a design must survive the round trip bit for bit.
    note: a comment put first in the model.
    """
    spec.compile()  # to_xml wants a compiled spec
    root = ET.fromstring(spec.to_xml())
    if note:
        root.insert(0, ET.Comment(note))
    world = root.find("worldbody")
    tendons = [el for group in root.iter("tendon") for el in group if el.tag in ("spatial", "fixed")]
    actuators = [el for group in root.iter("actuator") for el in group if el.tag is not ET.Comment]
    # Each XML element is paired with its spec object by place, not by name: unnamed parts must each
    # keep their own values (a lookup of the name "" would find one of them for all).
    degree = bool(spec.compiler.degree)
    for el, site in _paired(world.iter("site"), spec.sites, "site"):
        _place(el, site, degree)
    for el, g in _paired(world.iter("geom"), spec.geoms, "geom"):
        _place(el, g, degree)
    for el, f in _paired(world.iter("frame"), spec.frames, "frame"):
        _place(el, f, degree)
    for el, b in _paired(world.iter("body"), [b for b in spec.bodies if b != spec.worldbody], "body"):
        _place(el, b, degree)
        inertial = el.find("inertial")
        if inertial is not None:
            inertial.set("mass", _fmt(b.mass))
    for el, t in _paired(tendons, spec.tendons, "tendon"):
        for attr in ("stiffness", "damping"):
            v = np.asarray(getattr(t, attr))
            el.set(attr, _fmt(v[:1] if not v[1:].any() else v))
        if el.tag == "spatial":
            el.set("springlength", _fmt(t.springlength))
        el.set("frictionloss", _fmt(t.frictionloss))
        if t.frictionloss:  # the friction's solref sets its accuracy: written exactly, as it ran
            el.set("solreffriction", _fmt(t.solref_friction))
            el.set("solimpfriction", _fmt(t.solimp_friction))
    joints = [el for el in world.iter() if el.tag in ("joint", "freejoint")]
    for el, j in _paired(joints, spec.joints, "joint"):
        for attr in ("stiffness", "damping"):
            v = np.asarray(getattr(j, attr))
            if v.any():
                el.set(attr, _fmt(v[:1] if not v[1:].any() else v))
        if j.frictionloss:
            el.set("frictionloss", _fmt(j.frictionloss))
            el.set("solreffriction", _fmt(j.solref_friction))
            el.set("solimpfriction", _fmt(j.solimp_friction))
    for el in root.iter("numeric"):
        n = spec.numeric(el.get("name", ""))
        if n is not None:
            el.set("data", _fmt(n.data))
    for el, a in _paired(actuators, spec.actuators, "actuator"):
        if a.forcelimited == mujoco.mjtLimited.mjLIMITED_TRUE:
            el.set("forcelimited", "true")
            el.set("forcerange", _fmt(a.forcerange))
        if a.name.startswith(control_mod.ACTUATOR_PREFIX):  # a controlled damper's
            el.set("gainprm", _fmt(a.gainprm[:3]))
            el.set("dynprm", _fmt(a.dynprm[:1]))
    opt = root.find("option")
    if opt is None:
        opt = ET.Element("option")
        root.insert(1, opt)
    opt.set("gravity", _fmt(spec.option.gravity))
    opt.set("timestep", _fmt(spec.option.timestep))
    compiler = root.find("compiler")
    if compiler is None:
        compiler = ET.Element("compiler")
        root.insert(0, compiler)
    compiler.set("eulerseq", "".join(spec.compiler.eulerseq))  # the writer leaves it out; euler= needs it
    if folder:  # the writer puts <include>s inline; the asset files stay where the model found them
        for attr in ("meshdir", "texturedir"):
            compiler.set(attr, str(Path(folder) / (getattr(spec, attr) or "")))
    ET.indent(root, space="  ")
    return ET.tostring(root, encoding="unicode") + "\n"


DEFAULT_MACHINE = "rig"  # fitted to the paper's rig (twin calibrate; models/rig.json)


def resolve_machine_path(name: str) -> Path:
    """A machine file: a path, or the name of a shipped machine (rig, paper-sim)."""
    p = Path(name)
    shipped = models_dir() / f"{name}.json"
    if p.suffix != ".json" and not p.exists() and shipped.exists():
        return shipped
    return p


def paper_rig(twin: TwinModel) -> bool:
    """Whether a model declares the paper's six variables, and besides them at most a semi-active
    law's parameters (the paper's machine with controlled dampers is still the paper's rig)."""
    names = twin.variable_names
    six = len(PAPER_VARIABLES)
    return names[:six] == PAPER_VARIABLES and all(
        t.kind == variables_mod.CONTROL for v in twin.variables[six:] for t in v.targets)


def default_machine(twin: TwinModel, name: str | None = None) -> Machine:
    """The machine a run uses: the named one ('model': the model file's own), else, by default, rig on
    a shipped model of the paper's rig (paper_rig: the paper's six variables, perhaps with a
    semi-active law's), else the model's own.
    The one home of this rule: every command uses it, and so should API callers that want the same
    numbers (twin.simulate/evaluate with machines=None run the model file's own machine)."""
    if name is None:
        shipped = Path(twin.where).resolve().parent == models_dir().resolve()
        name = DEFAULT_MACHINE if shipped and paper_rig(twin) else "model"
    if name == "model":
        return twin.machine
    return Machine.load(resolve_machine_path(name), base=twin.machine)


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
        raise ModelError(f"{twin.where}: cannot hold the cabinet still: {_one_line(e)}") from None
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
        raise ModelError(f"cannot read model file {str(p)!r}: {_one_line(e)}") from None
    return TwinModel(xml, where=str(p), files=read_files(p, xml))
