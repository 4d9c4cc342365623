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
    """(XML element, spec object) pairs, matched by name (exact_xml names every part before writing:
    the writer's document order is not the spec's, e.g. for a body's <frame>s), checked to be the same parts."""
    elements, items = list(elements), list(items)
    by_name = {el.get("name", ""): el for el in elements}
    if len(by_name) != len(elements) or len(elements) != len(items) or any(x.name not in by_name for x in items):
        raise ModelError(f"the export's {what}s do not line up with the model's ({len(elements)} written, "
                         f"{len(items)} in the model); this is a bug in twin")
    return [(by_name[x.name], x) for x in items]


def _name_for_writing(groups: dict[str, list]) -> list:
    """Give every unnamed part a placeholder name unique in its kind, so the writer's output pairs
    with the spec by name; returns the parts named (exact_xml unnames them again)."""
    named = []
    for kind, items in groups.items():
        taken = {x.name for x in items}
        for i, x in enumerate(items):
            if not x.name:
                name = f"twin_unnamed_{kind}_{i}"
                while name in taken:
                    name += "_"
                x.name = name
                taken.add(name)
                named.append(x)
    return named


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
    # Each XML element is paired with its spec object by name, every unnamed part named for the writing
    # (then unnamed again in the spec and the text): unnamed parts must each keep their own values, and
    # the writer's order is not the spec's (a body's <frame>s come after its child bodies; <replicate>'s
    # frames are written as frames).
    groups = {"site": list(spec.sites), "geom": list(spec.geoms), "frame": list(spec.frames),
              "body": [b for b in spec.bodies if b != spec.worldbody], "tendon": list(spec.tendons),
              "joint": list(spec.joints), "actuator": list(spec.actuators)}
    placeholders = _name_for_writing(groups)
    try:
        spec.compile()  # to_xml wants a compiled spec
        root = ET.fromstring(spec.to_xml())
        world = root.find("worldbody")
        written = {"site": world.iter("site"), "geom": world.iter("geom"), "frame": world.iter("frame"),
                   "body": world.iter("body"),
                   "tendon": [el for group in root.iter("tendon") for el in group if el.tag in ("spatial", "fixed")],
                   "joint": [el for el in world.iter() if el.tag in ("joint", "freejoint")],
                   "actuator": [el for group in root.iter("actuator") for el in group if el.tag is not ET.Comment]}
        pairs = {kind: _paired(written[kind], items, kind) for kind, items in groups.items()}
    finally:
        for x in placeholders:
            x.name = ""
    unnamed = {id(x) for x in placeholders}
    for el, x in (pair for kind in pairs.values() for pair in kind):
        if id(x) in unnamed:
            del el.attrib["name"]
    if note:
        root.insert(0, ET.Comment(note))
    degree = bool(spec.compiler.degree)
    for kind in ("site", "geom", "frame"):
        for el, x in pairs[kind]:
            _place(el, x, degree)
    for el, b in pairs["body"]:
        _place(el, b, degree)
        inertial = el.find("inertial")
        if inertial is not None:
            inertial.set("mass", _fmt(b.mass))
    for el, t in pairs["tendon"]:
        for attr in ("stiffness", "damping"):
            v = np.asarray(getattr(t, attr))
            el.set(attr, _fmt(v[:1] if not v[1:].any() else v))
        if el.tag == "spatial":
            el.set("springlength", _fmt(t.springlength))
        el.set("frictionloss", _fmt(t.frictionloss))
        if t.frictionloss:  # the friction's solref sets its accuracy: written exactly, as it ran
            el.set("solreffriction", _fmt(t.solref_friction))
            el.set("solimpfriction", _fmt(t.solimp_friction))
    for el, j in pairs["joint"]:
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
    for el, a in pairs["actuator"]:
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
