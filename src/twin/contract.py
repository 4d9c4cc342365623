"""The MJCF contract: which parts a washer model must have, and what it may declare in <custom>.

A model names its parts (defaults in twin.names) and may rename them or declare its design
variables in <custom> text/numeric fields, so a new geometry needs no Python:

    <text name="twin:tub" data="tub"/>                 body that carries the group (slide or free joints)
    <text name="twin:drum_joint" data="drum_spin"/>    hinge of the drum (angle grows with the spin)
    <text name="twin:spin_actuator" data="spin"/>      velocity servo on that hinge
    <text name="twin:unbalance" data="unbalance"/>     body on the drum holding the unbalance mass
    <text name="twin:cabinet" data="cabinet"/>         body with the anchors (fixed, or free on feet)
    <text name="twin:springs" data="spring1 spring2"/> spatial tendons, one site on the tub, one off it
    <text name="twin:dampers" data="damper1 damper2"/>
    <text name="twin:variables" data="k c xs zs xd zd"/>   which design variables the model lets vary
    <numeric name="twin:levels:k" data="5000 ... 7500"/>   discrete levels of a variable, or
    <numeric name="twin:bounds:c" data="150 400"/>         a continuous range
    <text name="twin:feet" data="foot1 foot2 foot3 foot4"/> geoms touching the floor (free cabinet)
    <text name="twin:floor" data="floor"/>
    <text name="twin:front" data="tub_front"/>  <text name="twin:rear" data="tub_rear"/>  sites (3D)
    <numeric name="twin:gravity" data="1"/>    always simulate with gravity and spring preload

The design variables are the paper's (PAPER.md section 3), applied to every declared element with
the element's own signs: spring e runs from its tub site by (sx xs, dy, sz zs) to its anchor, where
sx, sz are the signs of its vector in the XML and dy its (kept) offset along the drum axis. k is the
stiffness of one side: the springs on the +x side share it equally (front and rear pairs get k/2).
"""

from __future__ import annotations

import dataclasses

import mujoco
import numpy as np

from twin import names
from twin.design import FIELDS
from twin.errors import ModelError

PREFIX = "twin:"
ROLES = {"tub": names.TUB_BODY, "drum_joint": names.DRUM_JOINT, "spin_actuator": names.SPIN_ACTUATOR,
         "unbalance": names.UNBALANCE_BODY, "cabinet": names.CABINET_BODY}


@dataclasses.dataclass(frozen=True)
class Element:
    """One spring or damper: a spatial tendon from its cabinet anchor to its tub attachment."""

    name: str
    kind: str  # "spring" | "damper"
    tub_site: str
    cabinet_site: str
    sign_x: float  # signs of the element vector (tub site -> anchor) in x and z
    sign_z: float
    share: float  # fraction of the per-side k (or c) this element carries

    @property
    def sensors(self) -> dict[str, str]:
        return {"length": f"{self.name}_length", "velocity": f"{self.name}_velocity",
                "tub_pos": f"{self.name}_tub_pos", "cabinet_pos": f"{self.name}_cabinet_pos"}


@dataclasses.dataclass(frozen=True)
class Contract:
    """The resolved names of a model's parts and its declared design variables."""

    tub: str
    drum_joint: str
    spin_actuator: str
    unbalance: str
    cabinet: str
    elements: tuple[Element, ...]
    variables: tuple[str, ...]
    levels: dict
    bounds: dict
    tub_free: bool  # the tub has rotational freedom (3D)
    cabinet_free: bool  # the cabinet stands on the floor (free joint)
    needs_gravity: bool = False  # declared, or implied by a free cabinet
    feet: tuple[str, ...] = ()
    floor: str | None = None
    front: str | None = None
    rear: str | None = None

    @property
    def springs(self) -> tuple[Element, ...]:
        return tuple(e for e in self.elements if e.kind == "spring")

    @property
    def dampers(self) -> tuple[Element, ...]:
        return tuple(e for e in self.elements if e.kind == "damper")

    @property
    def element_names(self) -> tuple[str, ...]:
        return tuple(e.name for e in self.elements)


def _text(spec: mujoco.MjSpec, key: str) -> str | None:
    t = spec.text(PREFIX + key)
    return t.data.strip() if t is not None else None


def _found(items) -> str:
    got = sorted(x.name for x in items if x.name and x.name != "world")
    return ", ".join(got) if got else "none"


def _subtree(model: mujoco.MjModel, root: int) -> set[int]:
    out = {root}
    for b in range(model.nbody):
        p = b
        while p > 0:
            if p in out:
                out.add(b)
                break
            p = model.body_parentid[p]
    return out


def resolve(spec: mujoco.MjSpec, where: str) -> Contract:
    """Check a spec against the contract; raise ModelError listing every problem at once."""
    problems: list[str] = []
    role = {k: (_text(spec, k) or default) for k, default in ROLES.items()}
    lookups = {"tub": (spec.body, spec.bodies, "body"), "unbalance": (spec.body, spec.bodies, "body"),
               "cabinet": (spec.body, spec.bodies, "body"), "drum_joint": (spec.joint, spec.joints, "joint"),
               "spin_actuator": (spec.actuator, spec.actuators, "actuator")}
    for key, (lookup, everything, kind) in lookups.items():
        if lookup(role[key]) is None:
            problems.append(f"missing {kind} {role[key]!r} ({key.replace('_', ' ')}; found: {_found(everything)})")
    groups = {}
    for kind, default in (("springs", names.SPRINGS), ("dampers", names.DAMPERS)):
        declared = _text(spec, kind)
        listed = declared.split() if declared else list(default)
        missing = [n for n in listed if spec.tendon(n) is None]
        if missing:
            problems.append(f"missing {kind[:-1]} tendon(s) {', '.join(missing)} (found: {_found(spec.tendons)})")
        groups[kind] = [n for n in listed if spec.tendon(n) is not None]
        if not listed:
            problems.append(f"no {kind} declared")
    variables = (_text(spec, "variables") or " ".join(FIELDS)).split()
    for v in variables:
        if v not in FIELDS:
            problems.append(f"declared variable {v!r} is not one of {', '.join(FIELDS)}")
    levels, bounds = {}, {}
    gravity_flag = False
    for n in spec.numerics:
        if not n.name.startswith(PREFIX):
            continue
        if n.name == PREFIX + "gravity":
            gravity_flag = bool(n.data[0]) if len(n.data) else False
            continue
        parts = n.name[len(PREFIX):].split(":")
        if len(parts) != 2 or parts[0] not in ("levels", "bounds"):
            problems.append(f"unknown declaration {n.name!r} (expected twin:levels:VAR or twin:bounds:VAR)")
            continue
        kind, var = parts
        data = [float(x) for x in n.data]
        if var not in variables:
            problems.append(f"{n.name!r} declares {kind} for {var!r}, which is not a declared variable")
        elif kind == "levels" and (len(data) < 2 or np.any(np.diff(data) <= 0)):
            problems.append(f"{n.name!r}: levels must be two or more increasing numbers, got {data}")
        elif kind == "bounds" and (len(data) != 2 or not data[0] < data[1]):
            problems.append(f"{n.name!r}: bounds must be two numbers low < high, got {data}")
        else:
            (levels if kind == "levels" else bounds)[var] = tuple(data)
    for var in set(levels) & set(bounds):
        problems.append(f"variable {var!r} declares both levels and bounds")
    opt_names = {k: _text(spec, k) for k in ("front", "rear", "floor")}
    feet = tuple((_text(spec, "feet") or "").split())
    for k in ("front", "rear"):
        if opt_names[k] and spec.site(opt_names[k]) is None:
            problems.append(f"missing {k} site {opt_names[k]!r} (found: {_found(spec.sites)})")
    for g in feet + ((opt_names["floor"],) if opt_names["floor"] else ()):
        if spec.geom(g) is None:
            problems.append(f"missing geom {g!r} (feet/floor; found: {_found(spec.geoms)})")
    if problems:
        raise ModelError(f"{where}: model does not meet the twin contract: " + "; ".join(problems), problems)

    try:
        model = spec.compile()
    except Exception as e:
        raise ModelError(f"{where}: cannot compile MJCF: {' '.join(str(e).split())}") from None
    tub = model.body(role["tub"]).id
    tub_tree = _subtree(model, tub)
    drum = model.joint(role["drum_joint"])
    if int(drum.type[0]) != int(mujoco.mjtJoint.mjJNT_HINGE) or int(drum.bodyid[0]) not in tub_tree:
        problems.append(f"drum joint {role['drum_joint']!r} must be a hinge on a body inside the tub")
    ub = model.body(role["unbalance"]).id
    if int(drum.bodyid[0]) not in _subtree(model, ub) and ub not in _subtree(model, int(drum.bodyid[0])):
        problems.append(f"unbalance body {role['unbalance']!r} must turn with the drum joint")
    act = model.actuator(role["spin_actuator"])
    if int(act.trntype[0]) != int(mujoco.mjtTrn.mjTRN_JOINT) or int(act.trnid[0]) != drum.id:
        problems.append(f"spin actuator {role['spin_actuator']!r} must drive the drum joint")
    elif not (act.gainprm[0] > 0 and np.isclose(act.biasprm[2], -act.gainprm[0])):
        problems.append(f"spin actuator {role['spin_actuator']!r} must be a velocity servo (<velocity kv>)")
    for key in ("tub", "unbalance"):
        if not spec.body(role[key]).explicitinertial:
            problems.append(f"body {role[key]!r} needs an <inertial> element (twin sets its mass)")
    tub_joints = [int(model.jnt_type[j]) for j in range(model.njnt) if model.jnt_bodyid[j] == tub]
    free = int(mujoco.mjtJoint.mjJNT_FREE)
    if not tub_joints or any(t not in (int(mujoco.mjtJoint.mjJNT_SLIDE), free) for t in tub_joints):
        problems.append(f"tub {role['tub']!r} must move on slide joints or a free joint")
    cab = model.body(role["cabinet"]).id
    cabinet_free = any(model.jnt_bodyid[j] == cab and int(model.jnt_type[j]) == free for j in range(model.njnt))
    if cabinet_free and not feet:
        problems.append("a free cabinet needs its feet declared (<text name=\"twin:feet\" data=\"...\"/>)")
    data = mujoco.MjData(model)
    mujoco.mj_kinematics(model, data)
    elements = []
    for kind, group in (("spring", groups["springs"]), ("damper", groups["dampers"])):
        raw = []
        for name in group:
            i = model.tendon(name).id
            adr, num = model.tendon_adr[i], model.tendon_num[i]
            if num != 2 or any(int(model.wrap_type[adr + j]) != int(mujoco.mjtWrap.mjWRAP_SITE) for j in range(2)):
                problems.append(f"{kind} {name!r} must be a spatial tendon through exactly two sites")
                continue
            sites = [int(model.wrap_objid[adr + j]) for j in range(2)]
            on_tub = [int(model.site_bodyid[s]) in tub_tree for s in sites]
            if sum(on_tub) != 1:
                problems.append(f"{kind} {name!r} needs one site on the tub and one off it")
                continue
            ts, cs = (sites[0], sites[1]) if on_tub[0] else (sites[1], sites[0])
            v = data.site_xpos[cs] - data.site_xpos[ts]
            raw.append((name, model.site(ts).name, model.site(cs).name, v))
        for name, ts, cs, v in raw:
            sx = 1.0 if v[0] >= 0 else -1.0
            sz = 1.0 if v[2] >= 0 else -1.0
            same_side = sum(1 for r in raw if (1.0 if r[3][0] >= 0 else -1.0) == sx)
            elements.append(Element(name, kind, ts, cs, sx, sz, 1.0 / same_side))
    if problems:
        raise ModelError(f"{where}: model does not meet the twin contract: " + "; ".join(problems), problems)
    return Contract(tub=role["tub"], drum_joint=role["drum_joint"], spin_actuator=role["spin_actuator"],
                    unbalance=role["unbalance"], cabinet=role["cabinet"], elements=tuple(elements),
                    variables=tuple(variables), levels=levels, bounds=bounds,
                    tub_free=any(t == free for t in tub_joints), cabinet_free=cabinet_free,
                    needs_gravity=gravity_flag or cabinet_free, feet=feet,
                    floor=opt_names["floor"], front=opt_names["front"], rear=opt_names["rear"])


def add_sensors(spec: mujoco.MjSpec, c: Contract) -> None:
    """Add every sensor twin reads that the model does not already have (by name)."""
    S, O = mujoco.mjtSensor, mujoco.mjtObj

    def need(name, type_, objtype, objname):
        if spec.sensor(name) is None:
            spec.add_sensor(name=name, type=type_, objtype=objtype, objname=objname)

    imu = spec.site("twin_imu")
    if spec.sensor(names.SENSOR_TUB_ACC) is None and imu is None:
        imu = spec.body(c.tub).add_site(name="twin_imu", pos=[0, 0, 0])
    need(names.SENSOR_TUB_POS, S.mjSENS_FRAMEPOS, O.mjOBJ_BODY, c.tub)
    need(names.SENSOR_TUB_VEL, S.mjSENS_FRAMELINVEL, O.mjOBJ_BODY, c.tub)
    need(names.SENSOR_TUB_ACC, S.mjSENS_ACCELEROMETER, O.mjOBJ_SITE, "twin_imu")
    need(names.SENSOR_DRUM_ANGLE, S.mjSENS_JOINTPOS, O.mjOBJ_JOINT, c.drum_joint)
    need(names.SENSOR_DRUM_SPEED, S.mjSENS_JOINTVEL, O.mjOBJ_JOINT, c.drum_joint)
    for e in c.elements:
        s = e.sensors
        need(s["length"], S.mjSENS_TENDONPOS, O.mjOBJ_TENDON, e.name)
        need(s["velocity"], S.mjSENS_TENDONVEL, O.mjOBJ_TENDON, e.name)
        need(s["tub_pos"], S.mjSENS_FRAMEPOS, O.mjOBJ_SITE, e.tub_site)
        need(s["cabinet_pos"], S.mjSENS_FRAMEPOS, O.mjOBJ_SITE, e.cabinet_site)
    if c.tub_free:
        need(names.SENSOR_TUB_QUAT, S.mjSENS_FRAMEQUAT, O.mjOBJ_BODY, c.tub)
    for key, site in (("front", c.front), ("rear", c.rear)):
        if site:
            need(f"tub_{key}_pos", S.mjSENS_FRAMEPOS, O.mjOBJ_SITE, site)
    if c.cabinet_free:
        need(names.SENSOR_CABINET_POS, S.mjSENS_FRAMEPOS, O.mjOBJ_BODY, c.cabinet)
        for foot in c.feet:
            need(f"foot_{foot}_pos", S.mjSENS_FRAMEPOS, O.mjOBJ_GEOM, foot)
