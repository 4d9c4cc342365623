"""The MJCF contract: which parts a washer model must have, and what it may declare in <custom>.

A model names its parts (defaults in twin.core.names) and may rename them or declare its design
variables in <custom> text/numeric fields, so a new geometry needs no Python:

    <text name="twin:tub" data="tub"/>                 body that carries the group (slide, hinge or free joints)
    <text name="twin:drum_joint" data="drum_spin"/>    hinge of the drum (angle grows with the spin)
    <text name="twin:spin_actuator" data="spin"/>      velocity servo on that hinge
    <text name="twin:unbalance" data="unbalance"/>     body on the drum holding the unbalance mass
    <text name="twin:cabinet" data="cabinet"/>         body with the anchors (fixed, or free on feet)
    <text name="twin:springs" data="spring1 spring2"/> spatial tendons, one site on the tub, one off it
    <text name="twin:dampers" data="damper1 damper2"/>
    <text name="twin:variables" data="k c xs zs xd zd"/>   the design variables (twin.model.variables)
    <text name="twin:var:k" data="spring1.stiffness spring2.stiffness"/>   what each one drives
    <numeric name="twin:levels:k" data="5000 ... 7500"/>   discrete levels of a variable, and/or
    <numeric name="twin:bounds:c" data="150 400"/>         a continuous range
    <text name="twin:rest_length" data="xml"/>  xml (default): spring rest lengths as written, the
                                                tub starts from its static equilibrium; equilibrium:
                                                twin sets them so the drawn pose is the equilibrium
    <text name="twin:feet" data="foot1 foot2 foot3 foot4"/> spheres on the cabinet that stand on the
                                                floor (a free cabinet needs them; on a fixed one
                                                they give the 3D stepping criteria their lever arms)
    <text name="twin:floor" data="floor"/>
    <text name="twin:front" data="tub_front"/>  <text name="twin:rear" data="tub_rear"/>  sites (3D)
    <numeric name="twin:gravity" data="1"/>    the model is only meaningful with gravity
    <text name="twin:semiactive" data="damper1 damper2"/>  controlled dampers (twin.model.control):
    <text name="twin:control" data="schedule"/>            their law, and its parameters as
    <numeric name="twin:control:c_high" data="1200"/>      twin:control:NAME numerics

Elements (springs and dampers) are the tendons twin:springs / twin:dampers name (default
spring1 spring2 / damper1 damper2). A model that declares twin:var: targets and no element lists
uses every two-site spatial tendon between the group and the cabinet: a spring when it has a
stiffness, else a damper.
"""

from __future__ import annotations

import dataclasses

import mujoco
import numpy as np

from twin.core import names

from twin.model import variables as variables_mod
from twin.core.errors import ModelError
from twin.model import control as control_mod
from twin.model.variables import Variable

PREFIX = "twin:"
ROLES = {"tub": names.TUB_BODY, "drum_joint": names.DRUM_JOINT, "spin_actuator": names.SPIN_ACTUATOR,
         "unbalance": names.UNBALANCE_BODY, "cabinet": names.CABINET_BODY}
REST_MODES = ("xml", "equilibrium")


@dataclasses.dataclass(frozen=True)
class Element:
    """One spring or damper: a spatial tendon from its cabinet anchor to its tub attachment."""

    name: str
    kind: str  # "spring" | "damper"
    tub_site: str
    cabinet_site: str
    sign_x: float  # signs of the element vector (tub site -> anchor) in x and z
    sign_z: float
    share: float  # fraction of the per-side k (or c) this element carries (the implied paper six)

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
    variables: tuple[Variable, ...]
    tub_free: bool  # the tub has a free joint (3D)
    cabinet_free: bool  # the cabinet stands on the floor (free joint)
    needs_gravity: bool = False  # declared, or implied by a free cabinet
    feet: tuple[str, ...] = ()
    floor: str | None = None
    front: str | None = None
    rear: str | None = None
    tub_rotates: bool = False  # the tub has a rotational DOF (free joint or hinge)
    rest_length: str = "xml"  # twin:rest_length
    group_bodies: tuple[str, ...] = ()  # every body that moves with the tub (the oscillation group)
    notes: tuple[str, ...] = ()  # what inspect should say (e.g. a paper variable the layout cannot imply)
    control: control_mod.Control | None = None  # semi-active dampers: their law and its XML parameters
    # the centre of mass, in its body's frame, of each group body (and the cabinet) without an <inertial>:
    # the compiler's to derive (from its geoms, or none: a massless body), so the spec holds no ipos for it
    derived_com: tuple[tuple[str, tuple[float, float, float]], ...] = ()

    @property
    def springs(self) -> tuple[Element, ...]:
        return tuple(e for e in self.elements if e.kind == "spring")

    @property
    def dampers(self) -> tuple[Element, ...]:
        return tuple(e for e in self.elements if e.kind == "damper")

    @property
    def element_names(self) -> tuple[str, ...]:
        return tuple(e.name for e in self.elements)

    @property
    def variable_names(self) -> tuple[str, ...]:
        return tuple(v.name for v in self.variables)

    def com_in_body(self, spec: mujoco.MjSpec, body: str) -> list[float]:
        """Where a body's centre of mass lies in its frame: its <inertial pos>, else the compiler's."""
        derived = dict(self.derived_com)
        return list(derived[body]) if body in derived else list(spec.body(body).ipos)

    def variable(self, name: str) -> Variable:
        for v in self.variables:
            if v.name == name:
                return v
        raise KeyError(name)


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


def _fail(where: str, problems: list[str]):
    raise ModelError(f"{where}: model does not meet the twin contract: " + "; ".join(problems), problems)


def _two_site(model: mujoco.MjModel, i: int) -> list[int] | None:
    adr, num = model.tendon_adr[i], model.tendon_num[i]
    if num != 2 or any(int(model.wrap_type[adr + j]) != int(mujoco.mjtWrap.mjWRAP_SITE) for j in range(2)):
        return None
    return [int(model.wrap_objid[adr + j]) for j in range(2)]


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
    declares_targets = any(t.name.startswith(PREFIX + "var:") for t in spec.texts)
    listed_kinds = {}
    for kind, default in (("springs", names.SPRINGS), ("dampers", names.DAMPERS)):
        declared = _text(spec, kind)
        if declared is None and declares_targets:
            continue  # found from the tendons themselves, below
        listed = declared.split() if declared else list(default)
        missing = [n for n in listed if spec.tendon(n) is None]
        if missing:
            problems.append(f"missing {kind[:-1]} tendon(s) {', '.join(missing)} (found: {_found(spec.tendons)})")
        if not listed:
            problems.append(f"no {kind} declared")
        listed_kinds[kind] = [n for n in listed if spec.tendon(n) is not None]
    rest = _text(spec, "rest_length") or "xml"
    if rest not in REST_MODES:
        problems.append(f"twin:rest_length must be one of {', '.join(REST_MODES)}, got {rest!r}")
    gravity_flag = False
    g = spec.numeric(PREFIX + "gravity")
    if g is not None:
        gravity_flag = bool(g.data[0]) if len(g.data) else False
    opt_names = {k: _text(spec, k) for k in ("front", "rear", "floor")}
    feet = tuple((_text(spec, "feet") or "").split())
    for k in ("front", "rear"):
        if opt_names[k] and spec.site(opt_names[k]) is None:
            problems.append(f"missing {k} site {opt_names[k]!r} (found: {_found(spec.sites)})")
    for geom in feet + ((opt_names["floor"],) if opt_names["floor"] else ()):
        if spec.geom(geom) is None:
            problems.append(f"missing geom {geom!r} (feet/floor; found: {_found(spec.geoms)})")
    declaration_problems = variables_mod.check_declarations(spec)
    if spec.compiler.inertiafromgeom == mujoco.mjtInertiaFromGeom.mjINERTIAFROMGEOM_TRUE:
        problems.append('<compiler inertiafromgeom="true"> makes MuJoCo compute every mass from the geoms, so the '
                        'group and unbalance masses twin sets would be ignored; use inertiafromgeom="auto" or "false" '
                        'with <inertial> elements on the tub and the unbalance')
    if problems:  # the parts are missing: their checks, and the declarations' form, are all we can report
        _fail(where, problems + declaration_problems)

    try:
        model = spec.compile()
    except Exception as e:
        raise ModelError(f"{where}: cannot compile MJCF: {' '.join(str(e).split())}") from None
    tub = model.body(role["tub"]).id
    tub_tree = _subtree(model, tub)
    drum = model.joint(role["drum_joint"])
    drum_body = int(drum.bodyid[0])
    if int(drum.type[0]) != int(mujoco.mjtJoint.mjJNT_HINGE) or drum_body not in tub_tree:
        problems.append(f"drum joint {role['drum_joint']!r} must be a hinge on a body inside the tub")
    elif not (np.allclose(np.abs(model.jnt_axis[drum.id]), [0, 1, 0]) and np.allclose(model.jnt_pos[drum.id], 0)):
        problems.append(f"drum joint {role['drum_joint']!r} must turn about its body's y axis through the body's "
                        f"origin (axis=\"0 -1 0\" or \"0 1 0\", no pos); got axis {model.jnt_axis[drum.id].tolist()}, "
                        f"pos {model.jnt_pos[drum.id].tolist()}")
    ub = model.body(role["unbalance"]).id
    if drum_body not in _subtree(model, ub) and ub not in _subtree(model, drum_body):
        problems.append(f"unbalance body {role['unbalance']!r} must turn with the drum joint")
    act = model.actuator(role["spin_actuator"])
    if int(act.trntype[0]) != int(mujoco.mjtTrn.mjTRN_JOINT) or int(act.trnid[0]) != drum.id:
        problems.append(f"spin actuator {role['spin_actuator']!r} must drive the drum joint")
    elif not (act.gainprm[0] > 0 and np.isclose(act.biasprm[2], -act.gainprm[0]) and act.biasprm[1] == 0):
        problems.append(f"spin actuator {role['spin_actuator']!r} must be a velocity servo (<velocity kv>)")
    elif not act.gear[0] > 0:
        problems.append(f"spin actuator {role['spin_actuator']!r} needs a positive gear, got {act.gear[0]:g}")
    for key in ("tub", "unbalance"):
        if not spec.body(role[key]).explicitinertial:
            problems.append(f"body {role[key]!r} needs an <inertial> element (twin sets its mass)")
    free, hinge, slide = (int(mujoco.mjtJoint.mjJNT_FREE), int(mujoco.mjtJoint.mjJNT_HINGE),
                          int(mujoco.mjtJoint.mjJNT_SLIDE))
    tub_joints = [j for j in range(model.njnt) if model.jnt_bodyid[j] == tub]
    types = [int(model.jnt_type[j]) for j in tub_joints]
    if not types or any(t not in (slide, hinge, free) for t in types) or (free in types and len(types) > 1):
        problems.append(f"tub {role['tub']!r} must move on slide joints (and optionally hinges) or a free joint")
    for j in range(model.njnt):
        b = int(model.jnt_bodyid[j])
        if b in tub_tree and b != drum_body and b != tub and j != drum.id:
            problems.append(f"joint {model.joint(j).name or j!r} inside the oscillation group is not supported "
                            "(the group moves as one body apart from the drum)")
    # Inertia the body masses do not carry would be missing from the force on the cabinet.
    for j in tub_joints + [drum.id]:
        dofs = range(int(model.jnt_dofadr[j]), int(model.jnt_dofadr[j]) + (6 if int(model.jnt_type[j]) == free else 1))
        if j != drum.id and any(model.dof_armature[d] != 0 for d in dofs):
            problems.append(f"armature on tub joint {model.joint(j).name!r} is refused: twin takes the force on the "
                            "cabinet from the group's body masses; give the mass to a body instead")
    cab = model.body(role["cabinet"]).id
    cabinet_free = any(model.jnt_bodyid[j] == cab and int(model.jnt_type[j]) == free for j in range(model.njnt))
    if cabinet_free and not feet:
        problems.append("a free cabinet needs its feet declared (<text name=\"twin:feet\" data=\"...\"/>)")
    cabinet_tree = _subtree(model, cab)
    for foot in feet:  # the 3D criteria take a foot's contact point as the lowest point of a sphere
        g = model.geom(foot)
        if int(g.type[0]) != int(mujoco.mjtGeom.mjGEOM_SPHERE) or int(g.bodyid[0]) not in cabinet_tree:
            problems.append(f"foot {foot!r} must be a sphere geom on the cabinet {role['cabinet']!r} (the stepping "
                            "criteria take its lowest point as where it stands)")
    data = mujoco.MjData(model)
    mujoco.mj_kinematics(model, data)
    if declares_targets and not listed_kinds:
        candidates = []
        for i in range(model.ntendon):
            sites = _two_site(model, i)
            if sites is None:
                continue
            on_tub = [int(model.site_bodyid[s]) in tub_tree for s in sites]
            if sum(on_tub) == 1:
                candidates.append(model.tendon(i).name)
        listed_kinds = {"springs": [n for n in candidates if model.tendon_stiffness[model.tendon(n).id] != 0 or
                                    np.any(model.tendon_stiffnesspoly[model.tendon(n).id])],
                        "dampers": []}
        listed_kinds["dampers"] = [n for n in candidates if n not in listed_kinds["springs"]]
        unnamed = [i for i in range(model.ntendon) if not model.tendon(i).name and _two_site(model, i) is not None
                   and sum(int(model.site_bodyid[x]) in tub_tree for x in _two_site(model, i)) == 1]
        if unnamed:  # an element is found by its name; other tendons need none
            problems.append(f"{len(unnamed)} tendon(s) from the tub to the cabinet without a name; name every "
                            "spring and damper")
    listed_kinds.setdefault("springs", [])
    listed_kinds.setdefault("dampers", [])
    raw = []
    for kind, group in (("spring", listed_kinds["springs"]), ("damper", listed_kinds["dampers"])):
        for name in group:
            i = model.tendon(name).id
            sites = _two_site(model, i)
            if sites is None:
                problems.append(f"{kind} {name!r} must be a spatial tendon through exactly two sites")
                continue
            on_tub = [int(model.site_bodyid[s]) in tub_tree for s in sites]
            if sum(on_tub) != 1:
                problems.append(f"{kind} {name!r} needs one site on the tub and one off it")
                continue
            ts, cs = (sites[0], sites[1]) if on_tub[0] else (sites[1], sites[0])
            if cabinet_free and int(model.site_bodyid[cs]) not in _subtree(model, cab):
                problems.append(f"{kind} {name!r} joins the tub to body {model.body(int(model.site_bodyid[cs])).name!r}, "
                                "not to the cabinet standing on its feet")
                continue
            v = data.site_xpos[cs] - data.site_xpos[ts]
            raw.append((name, kind, model.site(ts).name, model.site(cs).name, v))
    if declares_targets and not any(r[1] == "spring" for r in raw):
        problems.append("the model needs at least one spring (a tendon with stiffness from the tub to the cabinet)")
    if declares_targets and not any(r[1] == "damper" for r in raw) and not any(
            model.tendon_damping[model.tendon(r[0]).id] > 0 or model.tendon_frictionloss[model.tendon(r[0]).id] > 0
            for r in raw):
        problems.append("the model needs at least one damper (a tendon with damping or frictionloss)")
    elements = []
    for name, kind, ts, cs, v in raw:
        sx = 1.0 if v[0] >= 0 else -1.0
        sz = 1.0 if v[2] >= 0 else -1.0
        same_side = sum(1 for r in raw if r[1] == kind and (1.0 if r[4][0] >= 0 else -1.0) == sx)
        elements.append(Element(name, kind, ts, cs, sx, sz, 1.0 / same_side))
    for e in elements:
        i = model.tendon(e.name).id
        if model.tendon_armature[i] != 0:
            problems.append(f"armature on tendon {e.name!r} is refused (inertia outside the body masses)")
        if np.any(spec.tendon(e.name).springyield):
            problems.append(f"springyield (plastic spring) on tendon {e.name!r} is not supported")
    if problems:
        _fail(where, problems + declaration_problems)
    group = {model.body(b).name for b in tub_tree}
    derived_com = tuple((name, tuple(float(x) for x in model.body(name).ipos)) for name in sorted(group | {role["cabinet"]})
                        if not spec.body(name).explicitinertial)
    joint_types = {model.joint(j).name: int(model.jnt_type[j]) for j in range(model.njnt) if model.joint(j).name}
    variables, var_problems, notes = variables_mod.declared(
        spec, tuple(elements), group, {role["tub"], role["unbalance"]}, joint_types, role["tub"], free in types)
    problems += declaration_problems + var_problems
    variables = variables_mod.add_ranges(spec, variables, problems)
    control, control_problems = control_mod.declared(spec, tuple(e.name for e in elements if e.kind == "damper"))
    problems += control_problems
    if control is not None:
        problems += _control_ranges(control, variables)
    if rest == "equilibrium" and any(t.attr == "springlength" for v in variables for t in v.targets):
        problems.append("twin:rest_length equilibrium sets the springs' rest lengths; a springlength "
                        "variable needs twin:rest_length xml")
    if problems:
        _fail(where, list(dict.fromkeys(problems)))  # a declaration's form is checked twice: report it once
    return Contract(tub=role["tub"], drum_joint=role["drum_joint"], spin_actuator=role["spin_actuator"],
                    unbalance=role["unbalance"], cabinet=role["cabinet"], elements=tuple(elements),
                    variables=variables, tub_free=free in types, cabinet_free=cabinet_free,
                    needs_gravity=gravity_flag or cabinet_free or bool(feet), feet=feet,
                    floor=opt_names["floor"], front=opt_names["front"], rear=opt_names["rear"],
                    tub_rotates=(free in types) or (hinge in types), rest_length=rest,
                    group_bodies=tuple(sorted(group)), notes=tuple(notes), control=control,
                    derived_com=derived_com)


def _control_ranges(control: control_mod.Control, variables) -> list[str]:
    """Law parameters that must stay ordered (on_rpm <= off_rpm, off_mm <= on_mm) must do so over
    every design the declared ranges allow, so an optimiser never draws a meaningless law."""
    spans = {name: (x, x) for name, x in control.params}
    for v in variables:
        for t in v.targets:
            if t.kind == "control":
                r = v.levels or v.bounds
                lo, hi = ((min(r), max(r)) if r is not None else (float("-inf"), float("inf")))
                spans[t.attr] = (t.factor * lo, t.factor * hi) if t.factor > 0 else (t.factor * hi, t.factor * lo)
    out = []
    for lo, hi in control_mod.ORDERED:
        if lo in spans and hi in spans and spans[lo][1] > spans[hi][0]:
            out.append(f"twin:control:{lo} may reach {spans[lo][1]:g} while twin:control:{hi} may go down to "
                       f"{spans[hi][0]:g}: declare ranges that keep {lo} <= {hi}")
    return out


def com_sensor(body: str) -> str:
    """Name of the sensor twin adds for a group body's centre-of-mass acceleration."""
    return f"twin_com_acc_{body}"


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
    if c.tub_rotates:
        need(names.SENSOR_TUB_QUAT, S.mjSENS_FRAMEQUAT, O.mjOBJ_BODY, c.tub)
    # The force the group gets from the cabinet is the sum of m a over its bodies (minus its weight):
    # one accelerometer-like frame sensor at each body's centre of mass (twin.sim.forces).
    for body in c.group_bodies:
        b = spec.body(body)
        site = f"twin_com_{body}"
        if spec.site(site) is None:
            b.add_site(name=site, pos=c.com_in_body(spec, body))
        need(com_sensor(body), S.mjSENS_FRAMELINACC, O.mjOBJ_SITE, site)
    for key, site in (("front", c.front), ("rear", c.rear)):
        if site:
            need(f"tub_{key}_pos", S.mjSENS_FRAMEPOS, O.mjOBJ_SITE, site)
    if c.cabinet_free:
        need(names.SENSOR_CABINET_POS, S.mjSENS_FRAMEPOS, O.mjOBJ_BODY, c.cabinet)
        need(names.SENSOR_CABINET_QUAT, S.mjSENS_FRAMEQUAT, O.mjOBJ_XBODY, c.cabinet)  # the body's own frame
    if c.feet:  # the 3D criteria: the group's moment on the cabinet, the cabinet's weight, the feet
        for body in c.group_bodies:
            site, kinds = f"twin_com_{body}", body_sensors(body)
            need(kinds["pos"], S.mjSENS_FRAMEPOS, O.mjOBJ_SITE, site)
            need(kinds["quat"], S.mjSENS_FRAMEQUAT, O.mjOBJ_SITE, site)
            need(kinds["angvel"], S.mjSENS_FRAMEANGVEL, O.mjOBJ_SITE, site)
            need(kinds["angacc"], S.mjSENS_FRAMEANGACC, O.mjOBJ_SITE, site)
        cab = spec.body(c.cabinet)
        if spec.site("twin_cabinet_com") is None:
            cab.add_site(name="twin_cabinet_com", pos=c.com_in_body(spec, c.cabinet))
        need(names.SENSOR_CABINET_COM, S.mjSENS_FRAMEPOS, O.mjOBJ_SITE, "twin_cabinet_com")
        for foot in c.feet:
            need(f"foot_{foot}_pos", S.mjSENS_FRAMEPOS, O.mjOBJ_GEOM, foot)
            if c.cabinet_free:  # the floor's normal force on the foot (contacts inside a site around it)
                geom = spec.geom(foot)
                site = f"twin_touch_{foot}"
                if spec.site(site) is None:
                    geom_body(spec, foot).add_site(name=site, pos=list(geom.pos), size=[1.5 * float(geom.size[0]), 0, 0],
                                                   type=mujoco.mjtGeom.mjGEOM_SPHERE)
                need(touch_sensor(foot), S.mjSENS_TOUCH, O.mjOBJ_SITE, site)


def body_sensors(body: str) -> dict[str, str]:
    """Names of the sensors twin adds at a group body's centre of mass for the moment on the cabinet."""
    return {k: f"twin_com_{k}_{body}" for k in ("pos", "quat", "angvel", "angacc")}


def touch_sensor(foot: str) -> str:
    """Name of the sensor twin adds for the floor's normal force on a foot."""
    return f"twin_touch_{foot}"


def geom_body(spec: mujoco.MjSpec, geom: str):
    """The body a geom of the spec belongs to."""
    for b in spec.bodies:
        if any(g.name == geom for g in b.geoms):
            return b
    raise ModelError(f"geom {geom!r} belongs to no body")
