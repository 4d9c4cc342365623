"""The design table: every value a design and machine write into a model, and where it lives — its
attribute in the spec, its array and index in the compiled MjModel, its field in MJWarp.

A write is keyed (kind, name, attr): the object's kind (tendon, joint, body, site, geom, actuator,
numeric), its name, and which of its values. ENTRIES says, for each (kind, attr), what the spec
path sets and which compiled arrays (Place) the value lands in. The spec writer
(twin.model.writer.write_spec), the compiled-model writer (DesignTable.write, used by
twin.sim.engine), the many-world copy (twin.sim.engine.worlds, COPIED), the read-back check
(twin.model.compiled.check_edits) and the warp engine's batched fields (WARP_FIELDS) all read this
one table, so a value cannot be written one way and checked or copied another.

A batch of designs goes in as arrays: DesignTable.arrays takes each key's values for n designs
((n,) or (n, k)) and returns each written field as an (n, ...) array of the whole field, the
template's values where no design writes.
"""

from __future__ import annotations

import dataclasses
from collections.abc import Iterable, Mapping

import mujoco
import numpy as np

from twin.model import variables as variables_mod

Key = tuple[str, str, str]  # (kind, name, attr)

OBJECTS = {"tendon": mujoco.mjtObj.mjOBJ_TENDON, "joint": mujoco.mjtObj.mjOBJ_JOINT,
           "body": mujoco.mjtObj.mjOBJ_BODY, "site": mujoco.mjtObj.mjOBJ_SITE, "geom": mujoco.mjtObj.mjOBJ_GEOM,
           "actuator": mujoco.mjtObj.mjOBJ_ACTUATOR, "numeric": mujoco.mjtObj.mjOBJ_NUMERIC}


@dataclasses.dataclass(frozen=True)
class Place:
    """One compiled array a written value lands in."""

    field: str  # the MjModel array (MJWarp's Model has the same name where it has the field)
    rows: str  # which of its entries: the object's "id", a joint's "dofs", the "free_quat" of a body's
    # free joint in qpos (4 entries), a numeric's "data"
    column: int | None = None  # the column written (None: the whole row, a scalar spread over it)
    warp: bool = True  # MJWarp holds the field (numeric data it does not: the host reads it)

    @property
    def per(self) -> str | None:
        """Which per-object map of the many-world model indexes the field (twin.sim.engine.worlds)."""
        return {"dofs": "dof", "free_quat": "qpos", "data": None}.get(self.rows, self.field.split("_")[0]
                                                                       .replace("jnt", "joint"))


@dataclasses.dataclass(frozen=True)
class Entry:
    """One kind of written value: the spec attribute the spec path sets, the compiled places, and
    the tolerance it is read back within (None: not read back as a field; the element vectors and
    the machine's masses and unbalance are checked in its stead, twin.model.compiled)."""

    spec: str | None  # the spec object's attribute (None: the compiled model alone, e.g. a site's body-frame pos)
    places: tuple[Place, ...]
    tol: float | None = 1e-12


ENTRIES: dict[tuple[str, str], Entry] = {
    ("tendon", "stiffness"): Entry("stiffness[0]", (Place("tendon_stiffness", "id"),)),
    ("tendon", "damping"): Entry("damping[0]", (Place("tendon_damping", "id"),)),
    ("tendon", "frictionloss"): Entry("frictionloss", (Place("tendon_frictionloss", "id"),)),
    # both ends of the rest-length range (no dead band); under gravity in equilibrium mode the
    # compiled lengths are the weight-carrying ones (twin.model.writer.carry_weight), read back there
    ("tendon", "springlength"): Entry("springlength", (Place("tendon_lengthspring", "id"),)),
    ("joint", "stiffness"): Entry("stiffness[0]", (Place("jnt_stiffness", "id"),)),
    ("joint", "damping"): Entry("damping[0]", (Place("dof_damping", "dofs"),)),
    ("joint", "frictionloss"): Entry("frictionloss", (Place("dof_frictionloss", "dofs"),)),
    # the drum hinge's clamp on the sum of its actuators' torques (a PI drive's torque limit)
    ("joint", "actfrclimited"): Entry("actfrclimited", (Place("jnt_actfrclimited", "id"),)),
    ("joint", "actfrcrange"): Entry("actfrcrange", (Place("jnt_actfrcrange", "id"),)),
    ("body", "mass"): Entry("mass", (Place("body_mass", "id"),)),
    ("body", "pos"): Entry("pos", (Place("body_pos", "id"),), tol=None),  # the unbalance: checked as the machine's
    # a tilted tub: its free joint starts (qpos0) and springs back (qpos_spring) to the new orientation
    ("body", "quat"): Entry("quat", (Place("body_quat", "id"), Place("qpos0", "free_quat"),
                                     Place("qpos_spring", "free_quat")), tol=None),
    ("site", "spec_pos"): Entry("pos", (), tol=None),  # in its <frame>'s frame, as the spec holds it
    ("site", "pos"): Entry(None, (Place("site_pos", "id"),), tol=None),  # in its body's frame; checked as vectors
    ("geom", "friction"): Entry("friction[0]", (Place("geom_friction", "id", 0),)),
    ("actuator", "forcelimited"): Entry("forcelimited", (Place("actuator_forcelimited", "id"),)),
    ("actuator", "forcerange"): Entry("forcerange", (Place("actuator_forcerange", "id"),)),
    # the drive's speed loop (twin.model.drive_loop): the spin servo's kv (gainprm[0], and -kv in
    # biasprm[2]); the integral actuator's kp (gainprm[0], and -kp in biasprm[1])
    ("actuator", "gainprm0"): Entry("gainprm[0]", (Place("actuator_gainprm", "id", 0),)),
    ("actuator", "biasprm1"): Entry("biasprm[1]", (Place("actuator_biasprm", "id", 1),)),
    ("actuator", "biasprm2"): Entry("biasprm[2]", (Place("actuator_biasprm", "id", 2),)),
    # a controlled damper's actuator (twin.model.control): -(c_high - c_low), and tau_s
    ("actuator", "gain"): Entry("gainprm[2]", (Place("actuator_gainprm", "id", 2),)),
    ("actuator", "tau"): Entry("dynprm[0]", (Place("actuator_dynprm", "id", 0),)),
    ("numeric", "data"): Entry("data", (Place("numeric_data", "data", warp=False),), tol=None),
}

# Every compiled field a design may write -> the many-world map that indexes it (None: no world copy)
COPIED: dict[str, str | None] = {p.field: p.per for e in ENTRIES.values() for p in e.places}
# The MJWarp fields a design may write (the warp engine batches them, with the derived constants)
WARP_FIELDS: tuple[str, ...] = tuple(dict.fromkeys(p.field for e in ENTRIES.values() for p in e.places if p.warp))


LIMITED = {True: mujoco.mjtLimited.mjLIMITED_TRUE, False: mujoco.mjtLimited.mjLIMITED_FALSE}


def write_spec(spec: mujoco.MjSpec, key: Key, x) -> None:
    """One written value into a spec, as ENTRIES says."""
    kind, name, attr = key
    if kind == "joint" and attr == "actfrclimited":
        spec.joint(name).actfrclimited = LIMITED[bool(x)]
    elif kind == "joint" and attr == "actfrcrange":
        spec.joint(name).actfrcrange = list(x)
    elif kind in ("tendon", "joint"):
        variables_mod.set_attribute(spec, kind, name, attr, x)
    elif kind == "body":
        body = spec.body(name)
        if attr == "quat":
            body.alt.type = mujoco.mjtOrientation.mjORIENTATION_QUAT
            body.quat = list(x)
        else:
            setattr(body, attr, x)
    elif kind == "site":
        if attr == "spec_pos":
            spec.site(name).pos = x
    elif kind == "geom":
        spec.geom(name).friction[0] = x
    elif kind == "actuator":
        a = spec.actuator(name)
        if attr == "forcelimited":
            a.forcelimited = LIMITED[bool(x)]
        elif attr == "forcerange":
            a.forcerange = list(x)
        elif attr in ("gainprm0", "biasprm1", "biasprm2"):  # one parameter, the others as they are
            prm = "gainprm" if attr == "gainprm0" else "biasprm"
            values = list(getattr(a, prm))
            values[ENTRIES[kind, attr].places[0].column] = x
            setattr(a, prm, values)
        else:  # a controlled damper's gain or time constant: the rest of its parameters zero
            prm = "gainprm" if attr == "gain" else "dynprm"
            values = [0.0] * len(getattr(a, prm))
            values[ENTRIES[kind, attr].places[0].column] = x
            setattr(a, prm, values)
    elif kind == "numeric":
        n = spec.numeric(name)
        if n is None:
            n = spec.add_numeric(name=name, size=len(x))
        n.size = len(x)
        n.data = x
    else:
        raise KeyError(f"no design-table entry for {kind}")


def _rows(model: mujoco.MjModel, kind: str, name: str, place: Place):
    """The index of a place's entries in the compiled array."""
    i = mujoco.mj_name2id(model, OBJECTS[kind], name)
    if i < 0:
        raise KeyError(f"{kind} {name!r}")
    if place.rows == "id":
        return i if place.column is None else (i, place.column)
    if place.rows == "dofs":
        return np.flatnonzero(model.dof_jntid == i)
    if place.rows == "data":
        adr = int(model.numeric_adr[i])
        return np.arange(adr, adr + int(model.numeric_size[i]))
    if place.rows == "free_quat":
        free = [j for j in np.flatnonzero(model.jnt_bodyid == i) if int(model.jnt_type[j]) == int(mujoco.mjtJoint.mjJNT_FREE)]
        return np.array([int(model.jnt_qposadr[j]) + 3 + k for j in free for k in range(4)], dtype=int)
    raise KeyError(place.rows)


class DesignTable:
    """A compiled model's design table: where each written value lives in it (found once per key)."""

    def __init__(self, model: mujoco.MjModel):
        self.model = model
        self._index: dict[Key, tuple] = {}

    def places(self, key: Key) -> tuple[tuple[Place, object], ...]:
        """(place, index) of every array the key's value lands in."""
        if key not in self._index:
            kind, name, attr = key
            self._index[key] = tuple((p, _rows(self.model, kind, name, p)) for p in ENTRIES[kind, attr].places)
        return self._index[key]

    def write(self, m: mujoco.MjModel, writes: Mapping[Key, object]) -> None:
        """The values into a compiled model of the same layout, as the compiler would have put them."""
        for key, x in writes.items():
            for p, idx in self.places(key):
                getattr(m, p.field)[idx] = x

    def read(self, m: mujoco.MjModel, key: Key) -> list[np.ndarray]:
        """What a compiled model holds at each place of key."""
        return [np.asarray(getattr(m, p.field)[idx]) for p, idx in self.places(key)]

    def fields(self, keys: Iterable[Key], warp: bool | None = None) -> tuple[str, ...]:
        """The compiled fields the keys write (warp True: only those MJWarp holds)."""
        return tuple(dict.fromkeys(p.field for k in keys for p, _ in self.places(k) if warp is None or p.warp == warp))

    def arrays(self, values: Mapping[Key, np.ndarray], n: int) -> dict[str, np.ndarray]:
        """Each written field for n designs, (n, ...) copies of the model's field with each design's
        values (values[key]: (n,) for a scalar, (n, k) for a vector) in their places."""
        out: dict[str, np.ndarray] = {}
        for key, x in values.items():
            x = np.asarray(x)
            for p, idx in self.places(key):
                if p.field not in out:
                    out[p.field] = np.repeat(getattr(self.model, p.field)[None], n, axis=0)
                arr = out[p.field]
                if isinstance(idx, tuple):
                    arr[(slice(None),) + idx] = x
                elif np.ndim(idx) == 0:
                    arr[:, idx] = x if x.ndim > 1 or arr.ndim == 2 else x[:, None]
                else:  # a list of entries (DOFs, qpos, data): a scalar spread over them, or a vector along them
                    arr[:, idx] = x[:, None] if x.ndim == 1 else x
        return out

    def columns(self, shapes: Iterable[tuple[Key, tuple[int, ...]]],
                fields: Iterable[str]) -> tuple[dict[str, tuple[np.ndarray, np.ndarray]], int]:
        """How a batch written as one designs x columns array lands in the fields: each key's values
        (of the given per-design shape) take the next columns, flattened; for every field among
        `fields`, (flat offsets in one world's row of it, the column each takes). And the number
        of columns."""
        keep = set(fields)
        col = 0
        parts: dict[str, tuple[list, list]] = {}
        for key, shape in shapes:
            width = int(np.prod(shape, dtype=int))
            ids = np.arange(col, col + width).reshape(shape)
            col += width
            for p, idx in self.places(key):
                if p.field not in keep:
                    continue
                arr = getattr(self.model, p.field)
                flat = np.arange(arr.size).reshape(arr.shape)[idx]
                offs, cols = parts.setdefault(p.field, ([], []))
                offs.append(np.ravel(flat))
                cols.append(np.ravel(np.broadcast_to(ids, np.shape(flat))))
        return {f: (np.concatenate(o), np.concatenate(c)) for f, (o, c) in parts.items()}, col

    def describe(self, keys: Iterable[Key], sources: Mapping[Key, tuple[str, ...]]) -> list[dict]:
        """One row per written value: what sets it (variables, machine values), the spec attribute,
        the compiled array and index, and the MJWarp field (None where MJWarp has none)."""
        rows = []
        for key in keys:
            kind, name, attr = key
            entry = ENTRIES[kind, attr]
            for p, idx in self.places(key) or ((None, None),):
                rows.append({"set_by": sources.get(key, ()), "object": f"{kind} {name}", "attr": attr,
                             "spec": f"{kind}({name!r}).{entry.spec}" if entry.spec else None,
                             "field": p.field if p else None,
                             "index": (np.asarray(idx).tolist() if p else None),
                             "warp": p.field if p is not None and p.warp else None})
        return rows
