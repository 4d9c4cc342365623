"""What a run needs of a model: the sensors its metrics read, the geoms that can touch, and the
engine's batching constants (measured by scripts/bench.py --worlds)."""

from __future__ import annotations

import re
import threading

import mujoco
import numpy as np

from twin.core import names
from twin.model.contract import com_sensor
from twin.model.twin_model import TwinModel


# Washers per MjModel by what a step involves, from scripts/bench.py --worlds (designs/s per thread,
# 12 s RK4 runs, 2 cores): plain (washer2d, washer3d) gains ~2x by 16-32 worlds and little beyond;
# a friction solver (washer2d_sidemotor) ~1.5x by 4-8; contacts (washer2d_floor) none: all worlds
# share one collision broadphase that grows with their square, so contact models run one per model.
WORLDS = {"plain": 32, "constraints": 8, "contacts": 1}
MAX_CONTACT_WORLDS = 31  # each world's colliding geoms get a contype/conaffinity bit of their own
HUGE_STATE = 1e8  # a world with |qpos| or |qvel| beyond this has blown up, whatever else it shows
FULL = mujoco.mjtState.mjSTATE_FULLPHYSICS
IN_FLIGHT = 2  # chunks prepared or rolling out while one is post-processed
ROLLOUTS = threading.Lock()  # one rollout at a time: MuJoCo's warning handler is process-wide
AT_DOF = re.compile(r"at DOF (\d+)")


def metric_sensors(twin: TwinModel) -> set[str]:
    """The sensors some metric reads: tub position, drum speed and angle, the group's centre-of-mass
    accelerations (the cabinet force), and the 3D and floor series (twin.sim.trajectories.extra_series)."""
    keep = {names.SENSOR_TUB_POS, names.SENSOR_DRUM_SPEED, names.SENSOR_DRUM_ANGLE, names.SENSOR_TUB_QUAT,
            names.SENSOR_CABINET_POS, "tub_front_pos", "tub_rear_pos"}
    keep |= {com_sensor(b) for b in twin.contract.group_bodies}
    keep |= {s.name for s in twin.spec().sensors if s.name.startswith(("foot_", "twin_touch_", "twin_com_"))}
    keep |= {names.SENSOR_CABINET_QUAT, names.SENSOR_CABINET_COM}
    return keep


def trim(spec: mujoco.MjSpec, sensors: set[str] | None = None, geoms: bool = False) -> None:
    """Leave out of an engine model what its runs never read: the sensors not in `sensors` (None:
    keep all), the lights, and with geoms=True every geom that gives its body no mass (geoms_idle
    decides when that is safe; a geom the body's mass and inertia come from stays)."""
    if sensors is not None:
        for s in [s for s in spec.sensors if s.name not in sensors]:
            spec.delete(s)
    for item in list(spec.lights) + ([g for g in spec.geoms if massless(spec, g)] if geoms else []):
        spec.delete(item)


def massless(spec: mujoco.MjSpec, geom) -> bool:
    """Whether a geom gives its body no mass or inertia: the world's, one under inertiafromgeom
    "false", or one of a body with its own <inertial> under "auto" (under "true" every geom counts)."""
    how = spec.compiler.inertiafromgeom
    body = geom.parent
    if body == spec.worldbody or how == mujoco.mjtInertiaFromGeom.mjINERTIAFROMGEOM_FALSE:
        return True
    return how == mujoco.mjtInertiaFromGeom.mjINERTIAFROMGEOM_AUTO and bool(body.explicitinertial)


# Sensors that read geoms (directly, or rays and contacts against them): a model with one keeps its geoms.
_GEOM_SENSORS = {int(getattr(mujoco.mjtSensor, f"mjSENS_{n}")) for n in
                 ("RANGEFINDER", "TOUCH", "CONTACT", "GEOMDIST", "GEOMNORMAL", "GEOMFROMTO")
                 if hasattr(mujoco.mjtSensor, f"mjSENS_{n}")}


def geoms_idle(model: mujoco.MjModel) -> bool:
    """Whether the geoms take no part in a run: nothing can touch, no fluid, no sensor or tendon
    reads them (trim keeps those a body's mass comes from; Base checks the masses come out unchanged)."""
    geom = int(mujoco.mjtObj.mjOBJ_GEOM)
    wraps = {int(mujoco.mjtWrap.mjWRAP_SPHERE), int(mujoco.mjtWrap.mjWRAP_CYLINDER)}
    return not (can_touch(model) or model.opt.density or model.opt.viscosity or np.any(model.opt.wind)
                or np.any(model.sensor_objtype == geom) or np.any(model.sensor_reftype == geom)
                or any(int(t) in _GEOM_SENSORS for t in model.sensor_type)
                or any(int(w) in wraps for w in model.wrap_type) or model.nflex)


def can_touch(model: mujoco.MjModel) -> bool:
    return bool(np.any((model.geom_contype[:, None] & model.geom_conaffinity[None, :]) != 0)) or model.npair > 0
