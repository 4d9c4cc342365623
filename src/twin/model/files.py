"""A model's files and its exact export: the MJCF text with every file it refers to, parsed into a
spec from them alone, and written back out with every value twin writes at full precision."""

from __future__ import annotations

import dataclasses
import xml.etree.ElementTree as ET
from pathlib import Path

import mujoco
import numpy as np

from twin.core.errors import ModelError
from twin.model import control as control_mod


def one_line(msg) -> str:
    """A message on one line (MuJoCo's parser errors span several)."""
    return " ".join(str(msg).split())


@dataclasses.dataclass(frozen=True)
class Files:
    """The files a model's MJCF refers to (<include>, <asset><model> parts for <attach>, meshes,
    textures, height fields, skins), read from the model's folder when it loads: they travel with its
    text (to Dask workers, into checkpoints), so no reference ever resolves against the working directory."""

    folder: str = ""  # the model file's folder ("" for a model given as text: the working directory)
    # <include> and <asset><model> files (MuJoCo's parser reads both through its include map): file
    # attribute as written -> content
    includes: tuple[tuple[str, bytes], ...] = ()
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
        parts = [(inc.get("file"), "<include>") for inc in root.iter("include")]
        parts += [(m.get("file"), f"<model> {m.get('name') or '(unnamed)'}")
                  for asset in root.iter("asset") for m in asset.iter("model")]
        for name, what in parts:
            if name and name not in includes:
                includes[name] = read(name, what)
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
        raise ModelError(f"{where}: cannot parse MJCF: {one_line(e)}") from None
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
