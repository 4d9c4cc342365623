"""Compiled models, read and checked: the machine a compiled model runs, and the read-back that every
value a design wrote is in it (a difference is a bug in twin: it stops the run)."""

from __future__ import annotations

import math

import mujoco
import numpy as np

from twin.core import names
from twin.core.errors import ModelError
from twin.core.machine import Machine
from twin.model import statics
from twin.model.contract import Contract
from twin.model.design_table import ENTRIES, DesignTable
from twin.model.geometry import inside, unbalance_in_drum
from twin.model.writer import Edits, group_ids, integrator_name

MASS_REL_TOL = 1e-9  # the compiled masses must be the requested ones to this (relative)
ANCHOR_TOL_M = 1e-9  # a compiled element vector must be the design's to this (rounding is ~1e-16 m)


def numeric(spec: mujoco.MjSpec, name: str, default: float) -> float:
    n = spec.numeric(name)
    return float(n.data[0]) if n is not None and len(n.data) else default


def torque_limit(model: mujoco.MjModel, actuator: str) -> float:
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


def read_machine(spec: mujoco.MjSpec, model: mujoco.MjModel, c: Contract) -> Machine:
    """The machine a model draws."""
    data = mujoco.MjData(model)
    mujoco.mj_kinematics(model, data)
    x, y, z = unbalance_in_drum(model, data, c)
    return Machine(
        group_mass_kg=float(model.body_subtreemass[model.body(c.tub).id]),
        unbalance_mass_kg=float(model.body_mass[model.body(c.unbalance).id]),
        unbalance_radius_m=math.hypot(x, z),
        unbalance_angle_rad=math.atan2(z, x),
        machine_mass_kg=numeric(spec, names.NUMERIC_MACHINE_MASS, Machine.machine_mass_kg),
        friction=numeric(spec, names.NUMERIC_FRICTION, Machine.friction),
        unbalance_offset_m=y,
        motor_torque_limit_Nm=torque_limit(model, c.spin_actuator),
        speed_ki_Nm=integral_gain(model, c.spin_actuator),
    )


def integral_gain(model: mujoco.MjModel, actuator: str) -> float:
    """The PI drive's integral gain on the drum (N m/rad): twin's integral actuator's kp times the spin
    servo's gear squared (twin.model.drive_loop); 0 in a model without it."""
    i = mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_ACTUATOR, names.SPIN_INTEGRAL)
    if i < 0:
        return 0.0
    g = float(model.actuator(actuator).gear[0])
    return float(model.actuator_gainprm[i, 0]) * g * g


def check_options(model: mujoco.MjModel, want: dict, where: str) -> None:
    """The compiled <option> must be what the run asked for (want: gravity, timestep, integrator;
    a mismatch is a bug in twin)."""
    got = {"gravity": tuple(float(x) for x in model.opt.gravity), "timestep": float(model.opt.timestep),
           "integrator": integrator_name(model.opt.integrator)}
    bad = [f"{k} {got[k]} instead of {want[k]}" for k in want if got[k] != want[k]]
    if bad:
        raise ModelError(f"{where}: the compiled model does not run the requested options ({', '.join(bad)}); "
                         "this is a bug in twin")


def check_compiled(spec: mujoco.MjSpec, model: mujoco.MjModel, machine: Machine, c: Contract, where: str,
                   data: mujoco.MjData | None = None, edits: Edits | None = None,
                   table: DesignTable | None = None) -> None:
    """The masses and unbalance that run must be the machine's, or a ModelError that says why not;
    with edits, every value the design and machine wrote must be in the compiled model (check_edits).

    data: a scratch MjData of the model's sizes to use (reset here), else a new one; table: the
    model's design table (its indices found once), else a new one.
    """
    tub, _, ub, _ = group_ids(model, c)
    data = statics.scratch(model, data)
    mujoco.mj_kinematics(model, data)
    x, y, z = unbalance_in_drum(model, data, c)
    got = {"group_mass_kg": float(model.body_subtreemass[tub]), "unbalance_mass_kg": float(model.body_mass[ub]),
           "unbalance_radius_m": math.hypot(x, z), "unbalance_offset_m": float(y)}
    want = {k: getattr(machine, k) for k in got}
    if c.cabinet_free:
        cab = model.body(c.cabinet).id
        within = inside(model, tub, cab)
        got["machine_mass_kg"] = float(model.body_subtreemass[cab]) + (0.0 if within else float(model.body_subtreemass[tub]))
        want["machine_mass_kg"] = machine.machine_mass_kg
    bad = [k for k in got if not math.isclose(got[k], want[k], rel_tol=MASS_REL_TOL, abs_tol=1e-12)]
    if got["unbalance_radius_m"] > 0 and not bad:
        err = math.remainder(math.atan2(z, x) - machine.unbalance_angle_rad, 2 * math.pi)
        if abs(err) > 1e-9:
            bad.append("unbalance_angle_rad")
            got["unbalance_angle_rad"], want["unbalance_angle_rad"] = math.atan2(z, x), machine.unbalance_angle_rad
    if edits is not None and not bad:
        check_edits(model, data, edits, c, where, table)
    if bad:
        listing = ", ".join(f"{k} {got[k]:.6g} instead of {want[k]:.6g}" for k in bad)
        why = ("<compiler inertiafromgeom=\"true\"> makes MuJoCo compute every mass from the geoms; use "
               "inertiafromgeom=\"auto\" or \"false\" with <inertial> elements"
               if spec.compiler.inertiafromgeom == mujoco.mjtInertiaFromGeom.mjINERTIAFROMGEOM_TRUE
               else "check the unbalance body's <inertial pos> and the compiler's mass settings")
        raise ModelError(f"{where}: the compiled model does not run the requested machine ({listing}): {why}")


def check_edits(model: mujoco.MjModel, data: mujoco.MjData, e: Edits, c: Contract, where: str,
                table: DesignTable | None = None) -> None:
    """Read back from the compiled model (kinematics at qpos0 in data) what the edits asked for:
    each element's world vector from its tub site to its anchor, and every value the design table
    reads back (tendons' and joints' values, body masses, friction, the drive, the controlled
    dampers' actuators)."""
    bad = []
    table = table or DesignTable(model)
    for el in c.elements:
        want = e.vectors.get(el.name)
        if want is None:
            continue
        got = data.site(el.cabinet_site).xpos - data.site(el.tub_site).xpos
        if np.abs(got - want).max() > ANCHOR_TOL_M:
            bad.append(f"{el.name} vector {np.round(got, 6).tolist()} m instead of {np.round(want, 6).tolist()}")
    carried = c.rest_length == "equilibrium" and bool(np.any(model.opt.gravity))
    for key, x in e.writes.items():
        kind, name, attr = key
        tol = ENTRIES[kind, attr].tol
        if tol is None or (attr == "springlength" and carried):  # carry_weight set the lengths that carry the weight
            continue
        for got in table.read(model, key):
            want = np.broadcast_to(np.asarray(x, float), got.shape)
            if not np.allclose(got.astype(float), want, rtol=tol, atol=tol):
                bad.append(f"{kind} {name} {attr} {got.tolist()} instead of {np.asarray(x).tolist()}")
    if bad:
        raise ModelError(f"{where}: the compiled model does not hold what twin wrote ({'; '.join(bad)}); "
                         "this is a bug in twin, not a result")
