"""A rollout's state and sensors → checked Trajectory objects: the series the metrics read, the
status and message of every run (twin.sim.checks' bounds), tensions and rest offsets."""

from __future__ import annotations

import mujoco
import numpy as np

from twin.sim import control as control_mod
from twin.core import names
from twin.core.profiles import RPM
from twin.core.trajectory import Trajectory
from twin.model.statics import sag
from twin.model.twin_model import TwinModel
from twin.sim import forces
from twin.sim.drive import drive_torque
from twin.sim.checks import DIVERGED_EXCURSION_M, DIVERGED_SPIN_ERROR, SPEED_TOLERANCE, servo_too_coarse


def extra_series(get: forces.Slices, sens: np.ndarray, model: mujoco.MjModel) -> dict[str, np.ndarray]:
    out = {}
    wanted = [names.SENSOR_TUB_QUAT, "tub_front_pos", "tub_rear_pos", names.SENSOR_CABINET_POS,
              names.SENSOR_CABINET_QUAT]
    wanted += [model.sensor(i).name for i in range(model.nsensor)
               if model.sensor(i).name.startswith(("foot_", "twin_touch_"))]
    for name in wanted:
        if get.has(name):
            out[name] = get(sens, name)
    return out


def tub_travel(pos: np.ndarray, extra: dict[str, np.ndarray]) -> np.ndarray:
    """The tub centre's position pos (world, (..., 3)) as suspension travel: relative to the cabinet and
    in its frame where the cabinet moves (extra: extra_series' cabinet_pos and cabinet_quat), else as is."""
    if names.SENSOR_CABINET_POS in extra:
        pos = pos - extra[names.SENSOR_CABINET_POS]
        if names.SENSOR_CABINET_QUAT in extra:
            pos = forces.rotate(extra[names.SENSOR_CABINET_QUAT] * np.array([1.0, -1.0, -1.0, -1.0]), pos)
    return pos


def _tub_axes(model: mujoco.MjModel, twin: TwinModel) -> np.ndarray:
    """World directions the tub translates along (its slide axes; x, y, z for a free tub)."""
    tub = model.body(twin.contract.tub).id
    data = mujoco.MjData(model)
    mujoco.mj_kinematics(model, data)
    axes = []
    for j in range(model.njnt):
        if model.jnt_bodyid[j] != tub:
            continue
        if int(model.jnt_type[j]) == int(mujoco.mjtJoint.mjJNT_FREE):
            return np.eye(3)
        if int(model.jnt_type[j]) == int(mujoco.mjtJoint.mjJNT_SLIDE):
            axes.append(data.xaxis[j])
    return np.array(axes).reshape(-1, 3)


def _friction_separable(model: mujoco.MjModel, twin: TwinModel) -> bool:
    """Friction tensions can be told apart only when friction elements are the group's only
    non-passive coupling and the tub only translates."""
    c = twin.contract
    tub = model.body(c.tub).id
    tub_j = [j for j in range(model.njnt) if model.jnt_bodyid[j] == tub]
    others = (model.neq > 0 or any(model.jnt_limited[j] for j in tub_j)
              or any(model.dof_frictionloss[model.jnt_dofadr[j]] > 0 for j in tub_j)
              or any(model.jnt_stiffness[j] > 0 or model.dof_damping[model.jnt_dofadr[j]] > 0 for j in tub_j)
              or any(model.tendon_limited[model.tendon(e.name).id] for e in c.elements))
    return not (others or c.tub_rotates)



def trajectories(twin: TwinModel, ds, ms, ps, models, poses, state: np.ndarray, sens: np.ndarray,
                  warnings: list[str], t: np.ndarray, commands: dict, detail: str = "full") -> list[Trajectory]:
    """The checked trajectories of one chunk from its rollout (state and sensors per design, in the
    layout of its model). detail "metrics" leaves out what no metric reads: the accelerometer and
    the tensions (the models then need not have their sensors); "drive" what a drive record does
    not read (twin.measurement.drive): the tensions and, on feet, the cabinet's loads (its criteria's
    series), its drive torque and accelerometer kept."""
    for p in ps:
        if p not in commands:
            commands[p] = p.omega(t)
    w_cmd = np.array([commands[p] for p in ps])
    top = np.max(np.abs(w_cmd), axis=1)
    contract = twin.contract
    get = forces.Slices(models[0])
    extra = extra_series(get, sens, models[0])
    pos = tub_travel(get(sens, names.SENSOR_TUB_POS), extra)
    pos = pos - pos[:, :1]
    spin = get(sens, names.SENSOR_DRUM_SPEED)
    angle = get(sens, names.SENSOR_DRUM_ANGLE)
    force3 = forces.cabinet_force(models, sens, get, contract.group_bodies)
    dampers = {}
    if detail in ("full", "drive"):
        acc = get(sens, names.SENSOR_TUB_ACC)
        dampers = _controlled(twin, models, ps, state, sens, get, float(t[1] - t[0]) if len(t) > 1 else 0.0)
    if detail == "full":
        tension, note = _tensions(twin, models, sens, get, force3, dampers)
    elif detail == "drive":
        tension, note = np.empty(sens.shape[:2] + (0,)), "not computed (a drive record's run)"
    else:
        acc = tension = np.empty(sens.shape[:2] + (0,))
        note = "not computed (metrics only)"
    force = force3[..., [0, 2]]
    if contract.feet and detail != "drive":
        extra.update(cabinet_loads(twin, models, ms, sens, get))
    reset = ~np.all(np.diff(state[:, :, 0], axis=1) > 0, axis=1)
    finite = np.all(np.isfinite(sens), axis=(1, 2)) & np.all(np.isfinite(state), axis=(1, 2))
    excursion = np.max(np.abs(pos), axis=(1, 2))
    spin_error = np.max(np.abs(spin - w_cmd), axis=1)
    out = []
    for i, (d, m) in enumerate(zip(ds, ms)):
        torque = (drive_torque(models[i], ps[i], t, spin[i], contract.spin_actuator, contract.drum_joint, angle[i])
                  if detail != "metrics" else None)
        status, message = "ok", ""
        limit = SPEED_TOLERANCE[0] * top[i] + SPEED_TOLERANCE[1]
        if reset[i]:
            status, message = "diverged", "MuJoCo reset an unstable simulation" + (
                f" ({warnings[0]})" if warnings else "")
        elif not finite[i]:
            status, message = "diverged", "non-finite state"
        elif excursion[i] > DIVERGED_EXCURSION_M:
            status, message = "diverged", f"tub excursion above {DIVERGED_EXCURSION_M} m"
        elif spin_error[i] > DIVERGED_SPIN_ERROR * top[i] + 10.0:
            status, message = "diverged", "drum speed left its command (integrator unstable)"
        elif spin_error[i] > limit and (servo := servo_too_coarse(models[i], ps[i], twin)):
            status = "step_not_converged"
            message = (f"the drum missed its spin profile by up to {spin_error[i] / RPM:.1f} rpm, and {servo}: "
                       f"the step is too coarse for the spin servo; use a smaller --dt")
        elif spin_error[i] > limit:
            k = int(np.argmax(np.abs(spin[i] - w_cmd[i])))
            status = "speed_not_reached"
            message = (f"the drum missed its spin profile by up to {spin_error[i] / RPM:.1f} rpm (at t = {t[k]:.2f} s: "
                       f"{spin[i, k] / RPM:.1f} rpm for {w_cmd[i, k] / RPM:.1f}); it reached "
                       f"{np.max(spin[i]) / RPM:.1f} rpm of {top[i] / RPM:.1f} (bound "
                       f"{limit / RPM:.1f} rpm; " + (f"the motor's torque limit is {m.motor_torque_limit_Nm:g} N m)"
                                                    if m.torque_limited else
                                                    "check the spin actuator's ctrlrange, forcerange and gear)"))
        out.append(Trajectory(design=d, machine=m, profile=ps[i], t=t, x=pos[i, :, 0], z=pos[i, :, 2],
                              angle=angle[i] + m.unbalance_angle_rad, spin=spin[i], spin_command=commands[ps[i]],
                              acc=acc[i], tension=tension[i], force=force[i], status=status, message=message,
                              elements=contract.element_names, extra={k: v[i] for k, v in extra.items()},
                              spin_error_max=float(spin_error[i]),
                              rest_offset=_offset(twin, models[i], poses[i]), tension_note=note,
                              control={d: {k: v[i] for k, v in series.items()} for d, series in dampers.items()},
                              drive_torque=torque))
    return out


def cabinet_loads(twin: TwinModel, models, machines, sens: np.ndarray, get: forces.Slices) -> dict[str, np.ndarray]:
    """What the 3D criteria read (twin.core.criteria): everything on the cabinet but its feet (the group's
    wrench and the cabinet's weight; force, and moment about the footprint centre on the floor) and
    where each foot touches the floor relative to that centre, (nbatch, nstep, ...) each."""
    c = twin.contract
    m0 = models[0]
    radius = np.array([float(m0.geom_size[m0.geom(f).id, 0]) for f in c.feet])
    contact = np.stack([get(sens, f"foot_{f}_pos") for f in c.feet], axis=-2)  # (b, n, nfoot, 3)
    contact[..., 2] -= radius
    centre = contact.mean(axis=-2)
    force, moment = forces.group_wrench(models, sens, get, c.group_bodies, centre)
    gravity = np.array([m.opt.gravity for m in models])[:, None, :]
    cabinet = np.array([mc.machine_mass_kg - mc.group_mass_kg for mc in machines])[:, None, None]
    weight = cabinet * gravity
    com = get(sens, names.SENSOR_CABINET_COM)
    return {"cabinet_load_N": force + weight, "cabinet_load_Nm": moment + forces.cross(com - centre, weight),
            "feet_xy_m": contact[..., :2] - centre[..., None, :2]}


def _controlled(twin: TwinModel, models, ps, state: np.ndarray, sens: np.ndarray, get: forces.Slices,
                dt: float) -> dict[str, dict[str, np.ndarray]]:
    """Each controlled damper's series at the sample times (nbatch, nstep): command u, state s,
    coefficient c = c_low + (c_high - c_low) s (N s/m), viscous force c v (N, > 0 pulls) and the
    power it dissipates c v^2 (W). Sensors of step k are read at its start, where the state is the
    previous step's end (s = 0 at t = 0). u of a feedback law is filled in by twin.sim.feedback."""
    control = twin.contract.control
    if control is None:
        return {}
    m0 = models[0]
    nstep = state.shape[1]
    u = np.array([control_mod.commands(m, control, p, nstep, dt).get(control.actuators[0], np.full(nstep, np.nan))
                  for m, p in zip(models, ps)])
    out = {}
    for d in control.dampers:
        a = m0.actuator(control.actuator(d)).id
        col = 1 + m0.nq + m0.nv + int(m0.actuator_actadr[a])
        s = np.concatenate([np.zeros((state.shape[0], 1)), state[:, :-1, col]], axis=1)
        c_low = np.array([m.tendon_damping[m.tendon(d).id] for m in models])[:, None]
        dc = np.array([-m.actuator_gainprm[a, 2] for m in models])[:, None]
        c = c_low + dc * s
        rate = get(sens, f"{d}_velocity")
        out[d] = {"u": u, "s": s, "c_Ns_per_m": c, "force_N": c * rate, "power_W": c * rate ** 2,
                  "extra_N": dc * s * rate}
    return out


def _tensions(twin: TwinModel, models, sens: np.ndarray, get: forces.Slices, force3: np.ndarray,
              dampers: dict | None = None):
    """Each element's tension (nbatch, nstep, nelement) and a note of what it includes; the
    controlled dampers' extra viscous force (dampers: _controlled) is part of it."""
    contract = twin.contract
    tension = forces.passive_tensions(models, sens, get, contract.elements)
    note = "spring and viscous force"
    if dampers:
        tension = tension.copy()
        for d, series in dampers.items():
            tension[..., contract.element_names.index(d)] += series.pop("extra_N")
        note = "spring and viscous force (the controlled dampers' included)"
    fric = np.array([models[0].tendon_frictionloss[models[0].tendon(e.name).id] > 0 for e in contract.elements])
    if fric.any():
        recovered = None
        if _friction_separable(models[0], twin):
            units = forces.directions(sens, get, contract.elements)
            weight = np.array([[sum(m.body_mass[m.body(b).id] for b in contract.group_bodies)] for m in models])
            on_group = -force3 - weight[:, :, None] * np.array([m.opt.gravity for m in models])[:, None, :]
            recovered = forces.friction_tensions(on_group, tension, units, fric, _tub_axes(models[0], twin))
        if recovered is not None:
            tension = tension.copy()
            tension[..., fric] += recovered
            note = "spring, viscous and friction force (friction recovered from the cabinet force)"
        else:
            note = "spring and viscous force only: the friction elements' share cannot be told apart here"
    return tension, note


def _offset(twin: TwinModel, model: mujoco.MjModel, pose) -> tuple[float, ...]:
    return sag(model, pose, model.body(twin.contract.tub).id)

