"""Rerun recordings (.rrd) of simulations, optimisations and measurements, to open later with `rerun FILE.rrd`.

All rerun code of the project lives here. Every file gets its own explicit `rr.RecordingStream`
(never the global one), a stored blueprint (the layout the viewer opens with), and whole series
logged column-wise with `send_columns`. Files are written to a temporary name beside the target
and renamed when complete, so a failed recording leaves nothing half-written. Nothing opens a
viewer unless `spawn=True`.

API: `record_simulation`, `record_optimization`, `record_measurement` (each returns the path
written; bad input raises InputError before anything is written, a failed write RecordingError),
`check_path` (the early path check the CLI uses), `open_viewer`, and `RecordingReader` /
`read_series`, which read a file back with rerun's own reader (`rerun.chunk.RrdReader`).
Timelines: `sim_time` (simulations, s), `generation` (optimisations), `time` (measurements, s).
"""

from __future__ import annotations

import math
import os
import subprocess
import sys
import tempfile
import uuid
import warnings
from collections.abc import Mapping, Sequence
from pathlib import Path

import mujoco
import numpy as np
import pyarrow as pa
import rerun as rr
import rerun.blueprint as rrb
from rerun.chunk import RrdReader

from twin import names
from twin.design import FIELDS, UNITS, Design
from twin.errors import InputError, TwinError
from twin.metrics import METRIC_KEYS, Metrics, Windows, compute_metrics, stepping_margin
from twin.output import check_writable, default_file_mode
from twin.profiles import RPM

APP_ID = "twin"
SIM_TIMELINE = "sim_time"
GEN_TIMELINE = "generation"
MEAS_TIMELINE = "time"

HISTORY_KEYS = ("generation", "best_fitness", "mean_fitness", "total_fitness", "dead", "evaluations", "best_design")

GREY = (150, 150, 150, 255)
RED = (220, 40, 40, 255)
BLUE = (40, 90, 220, 255)
# Viridis, 6 anchors (dark blue = low fitness, yellow = high).
VIRIDIS = np.array([[68, 1, 84], [65, 68, 135], [42, 120, 142], [34, 168, 132], [122, 209, 81], [253, 231, 37]],
                   float)


# -- files -----------------------------------------------------------------------------------------

class RecordingError(TwinError):
    """A recording that could not be written completely (the file is then not created)."""


class _Rrd:
    """One .rrd file being written: explicit stream, blueprint stored, atomic rename on success."""

    def __init__(self, path: str | Path, what: str, blueprint: rrb.Blueprint, name: str):
        self.path = check_path(path, what)
        try:
            fd, tmp = tempfile.mkstemp(prefix=f".{self.path.name}.", suffix=".tmp", dir=self.path.parent)
        except OSError as e:
            raise RecordingError(f"cannot write recording {str(self.path)!r}: {e.strerror}") from None
        os.fchmod(fd, default_file_mode())
        os.close(fd)
        self.tmp = Path(tmp)
        self.rec = rr.RecordingStream(APP_ID, recording_id=uuid.uuid4())
        self.rec.save(self.tmp, default_blueprint=blueprint)
        self.rec.send_recording_name(name)

    def __enter__(self) -> rr.RecordingStream:
        return self.rec

    def __exit__(self, kind, value, tb):
        try:
            self.rec.flush()
            self.rec.disconnect()
            if kind is None:
                _check_complete(self.tmp, self.path)
                os.replace(self.tmp, self.path)
        except OSError as e:
            raise RecordingError(f"cannot write recording {str(self.path)!r}: {e.strerror or e}") from None
        finally:
            self.tmp.unlink(missing_ok=True)
        return False


def _check_complete(tmp: Path, path: Path) -> None:
    """The rerun file sink reports write errors only in its log: read the file back to be sure."""
    with warnings.catch_warnings():
        warnings.simplefilter("error")  # RrdReader warns (not raises) about a file without footer
        try:
            ok = bool(RrdReader(str(tmp)).recordings())
        except Exception as e:  # noqa: BLE001 - any failure to read back means an incomplete file
            raise RecordingError(f"recording {str(path)!r} could not be completed: {' '.join(str(e).split())}") \
                from None
    if not ok:
        raise RecordingError(f"recording {str(path)!r} could not be completed: no recording in the file")


def check_path(path: str | Path, what: str = "recording") -> Path:
    """Fail early (before any simulation) unless path is a writable file name ending in .rrd."""
    p = check_writable(path, what)
    if p is None:
        raise InputError(f"{what}: no path given")
    if p.suffix != ".rrd":
        raise InputError(f"{what} path {str(p)!r} must end in .rrd (the rerun viewer opens files by extension)")
    return p


def open_viewer(path: str | Path) -> subprocess.Popen:
    """Open a finished recording in the rerun viewer, detached (the `rerun` binary from rerun-sdk)."""
    return subprocess.Popen([sys.executable, "-m", "rerun", str(path)], stdin=subprocess.DEVNULL,
                            stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL, start_new_session=True)


# -- small helpers ---------------------------------------------------------------------------------

def _duration(t: np.ndarray, timeline: str = SIM_TIMELINE) -> rr.TimeColumn:
    """Time column: seconds on the sim_time/time timelines, integers on the generation timeline."""
    if timeline == GEN_TIMELINE:
        return rr.TimeColumn(timeline, sequence=np.asarray(t, np.int64))
    return rr.TimeColumn(timeline, duration=np.asarray(t, float))


def _series(rec, path: str, t, values, names_: Sequence[str] | str, colors=None, timeline=SIM_TIMELINE,
            width: float = 1.5) -> None:
    """A whole time series (n,) or (n, k) in one send_columns call, with its styling logged statically."""
    values = np.asarray(values, float)
    labels = [names_] if isinstance(names_, str) else list(names_)
    style = {"names": labels, "widths": [width] * len(labels)}
    if colors is not None:
        style["colors"] = colors
    rec.log(path, rr.SeriesLines(**style), static=True)
    rec.send_columns(path, indexes=[_duration(t, timeline)], columns=rr.Scalars.columns(scalars=values))


def _diverging(v: np.ndarray, scale: float) -> np.ndarray:
    """RGBA per value: blue (pushing, -scale) through grey (0) to red (pulling, +scale)."""
    s = np.clip(np.nan_to_num(v / scale), -1.0, 1.0)[..., None]
    grey, red, blue = (np.array(c[:3], float) for c in (GREY, RED, BLUE))
    rgb = np.where(s >= 0, grey + s * (red - grey), grey - s * (blue - grey))
    return np.concatenate([rgb, np.full(s.shape, 255.0)], axis=-1).astype(np.uint8)


def _viridis(f: np.ndarray, lo: float, hi: float) -> np.ndarray:
    """RGBA per fitness: viridis over [lo, hi]; dead (<= 0) or non-finite members grey."""
    f = np.asarray(f, float)
    u = np.clip(np.nan_to_num((f - lo) / (hi - lo if hi > lo else 1.0)), 0.0, 1.0)
    x = u * (len(VIRIDIS) - 1)
    i = np.minimum(x.astype(int), len(VIRIDIS) - 2)
    rgb = VIRIDIS[i] + (x - i)[:, None] * (VIRIDIS[i + 1] - VIRIDIS[i])
    rgb[~(np.isfinite(f) & (f > 0))] = GREY[:3]
    return np.concatenate([rgb, np.full((len(f), 1), 255.0)], axis=1).astype(np.uint8)


def _quat_xyzw(wxyz) -> np.ndarray:
    w, x, y, z = np.asarray(wxyz, float)
    return np.array([x, y, z, w])


def _quat_mul(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Hamilton product of xyzw quaternions (broadcasting over leading axes)."""
    ax, ay, az, aw = np.moveaxis(a, -1, 0)
    bx, by, bz, bw = np.moveaxis(b, -1, 0)
    return np.stack([aw * bx + ax * bw + ay * bz - az * by, aw * by - ax * bz + ay * bw + az * bx,
                     aw * bz + ax * by - ay * bx + az * bw, aw * bw - ax * bx - ay * by - az * bz], axis=-1)


def _fmt(v) -> str:
    if isinstance(v, (bool, np.bool_)):
        return "pass" if v else "FAIL"
    if isinstance(v, (int, np.integer)):
        return str(int(v))
    if isinstance(v, (float, np.floating)):
        return "NaN" if not math.isfinite(v) else f"{v:.6g}"
    return str(v)


def _table(rows: Mapping[str, object], head=("name", "value")) -> str:
    lines = [f"| {head[0]} | {head[1]} |", "|---|---|"]
    lines += [f"| {k} | {_fmt(v)} |" for k, v in rows.items()]
    return "\n".join(lines)


# -- simulation ------------------------------------------------------------------------------------

def _body_paths(model: mujoco.MjModel, prefix: str) -> list[str]:
    """Entity path of every body, following the MJCF's body tree under `<prefix>world`."""
    paths = [f"{prefix}world"]
    for b in range(1, model.nbody):
        name = model.body(b).name or f"body{b}"
        paths.append(f"{paths[model.body_parentid[b]]}/{name}")
    return paths


def _geom_archetype(model: mujoco.MjModel, g: int):
    """The geom as a rerun shape in its body's frame; None for types the scene does not draw."""
    kind = mujoco.mjtGeom(int(model.geom_type[g]))
    size, pos = model.geom_size[g], model.geom_pos[g]
    quat = [_quat_xyzw(model.geom_quat[g])]
    rgba = np.asarray(model.geom_rgba[g])
    color = [(np.clip(rgba, 0, 1) * 255).astype(np.uint8)]
    # See-through geoms (the cabinet outline, the tub shell around the drum) are drawn as wireframes.
    fill = "majorwireframe" if rgba[3] < 1.0 else "solid"
    name = model.geom(g).name or None
    labels = [name] if name else None
    G = mujoco.mjtGeom
    if kind == G.mjGEOM_BOX:
        return rr.Boxes3D(half_sizes=[size], centers=[pos], quaternions=quat, colors=color, fill_mode=fill,
                          labels=labels, show_labels=False)
    if kind == G.mjGEOM_PLANE:
        return rr.Boxes3D(half_sizes=[[size[0], size[1], 0.0]], centers=[pos], quaternions=quat, colors=color,
                          fill_mode=fill, labels=labels, show_labels=False)
    if kind == G.mjGEOM_CYLINDER:
        return rr.Cylinders3D(lengths=[2 * size[1]], radii=[size[0]], centers=[pos], quaternions=quat, colors=color,
                              fill_mode=fill, labels=labels, show_labels=False)
    if kind == G.mjGEOM_CAPSULE:
        return rr.Capsules3D(lengths=[2 * size[1]], radii=[size[0]], translations=[pos], quaternions=quat,
                             colors=color, labels=labels, show_labels=False)
    if kind in (G.mjGEOM_SPHERE, G.mjGEOM_ELLIPSOID):
        half = [size[0]] * 3 if kind == G.mjGEOM_SPHERE else size
        return rr.Ellipsoids3D(half_sizes=[half], centers=[pos], quaternions=quat, colors=color, fill_mode=fill,
                               labels=labels, show_labels=False)
    return None


def _rotate(q: np.ndarray, v: np.ndarray) -> np.ndarray:
    """Rotate vectors v (..., 3) by xyzw quaternions q (..., 4)."""
    u, w = q[..., :3], q[..., 3:]
    t = 2.0 * np.cross(u, v)
    return v + w * t + np.cross(u, t)


def _quat_from_mat(r: np.ndarray) -> np.ndarray:
    """xyzw quaternions of rotation matrices (n, 3, 3), vectorised (magnitudes from the diagonal,
    signs from the off-diagonal differences)."""
    d0, d1, d2 = r[:, 0, 0], r[:, 1, 1], r[:, 2, 2]
    w = 0.5 * np.sqrt(np.maximum(0.0, 1.0 + d0 + d1 + d2))
    x = 0.5 * np.sqrt(np.maximum(0.0, 1.0 + d0 - d1 - d2)) * np.sign(r[:, 2, 1] - r[:, 1, 2])
    y = 0.5 * np.sqrt(np.maximum(0.0, 1.0 - d0 + d1 - d2)) * np.sign(r[:, 0, 2] - r[:, 2, 0])
    z = 0.5 * np.sqrt(np.maximum(0.0, 1.0 - d0 - d1 + d2)) * np.sign(r[:, 1, 0] - r[:, 0, 1])
    q = np.stack([x, y, z, w], axis=1)
    return q / np.linalg.norm(q, axis=1, keepdims=True)


class _Poses:
    """Each body's pose relative to its parent over the run, from what the trajectory holds.

    Static bodies keep the MJCF pose. The tub translates by (x, z) along its slide joints, or,
    on a free joint, takes the world orientation `tub_quat` and the position implied by the
    `tub_front_pos` site (else its start plus (x, 0, z)); a free cabinet takes `cabinet_pos` and
    the orientation that best fits its feet (`foot_*_pos`); the drum turns by its hinge angle.
    """

    def __init__(self, model: mujoco.MjModel, contract, traj):
        n = len(traj.t)
        self.model, self.n = model, n
        data = mujoco.MjData(model)
        mujoco.mj_kinematics(model, data)
        self.data = data
        self.trans = {b: np.broadcast_to(model.body_pos[b], (n, 3)) for b in range(1, model.nbody)}
        self.quat = {b: np.broadcast_to(_quat_xyzw(model.body_quat[b]), (n, 4)) for b in range(1, model.nbody)}
        self.moving: set[int] = set()
        self.notes: list[str] = []
        ex = traj.extra
        cab = model.body(contract.cabinet).id
        if contract.cabinet_free and names.SENSOR_CABINET_POS in ex:
            self._free_cabinet(cab, contract, ex)
        tub = model.body(contract.tub).id
        disp = np.stack([traj.x, np.zeros(n), traj.z], axis=1)
        if contract.tub_free:
            self._free_tub(tub, contract, ex, disp)
        else:
            rot = np.empty(9)
            mujoco.mju_quat2Mat(rot, model.body_quat[tub])
            shift = np.zeros((n, 3))
            for j in range(model.body_jntadr[tub], model.body_jntadr[tub] + model.body_jntnum[tub]):
                axis = rot.reshape(3, 3) @ model.jnt_axis[j]  # parent frame
                shift += (disp @ axis)[:, None] * axis  # the slide coordinate is the displacement along it
            self.trans[tub] = model.body_pos[tub] + shift
            self.moving.add(tub)
        j = model.joint(contract.drum_joint).id
        drum = model.jnt_bodyid[j]
        q = traj.angle - traj.machine.unbalance_angle_rad  # the hinge angle (traj.angle adds beta0 back)
        hinge = np.concatenate([np.sin(q / 2)[:, None] * model.jnt_axis[j], np.cos(q / 2)[:, None]], axis=1)
        bq = _quat_xyzw(model.body_quat[drum])[None, :]
        anchor = model.jnt_pos[j]  # the hinge turns about this point of the drum frame
        self.quat[drum] = _quat_mul(bq, hinge)
        self.trans[drum] = model.body_pos[drum] + _rotate(bq, anchor - _rotate(hinge, anchor))
        self.moving.add(drum)

    def _free_cabinet(self, cab, contract, ex) -> None:
        m = self.model
        self.trans[cab] = np.asarray(ex[names.SENSOR_CABINET_POS], float)
        feet = [(m.geom_pos[m.geom(f).id], ex[f"foot_{f}_pos"]) for f in contract.feet if f"foot_{f}_pos" in ex]
        if len(feet) >= 3:  # orthogonal Procrustes of the feet: the cabinet's rocking
            local = np.array([g for g, _ in feet])
            world = np.stack([w for _, w in feet], axis=1) - self.trans[cab][:, None, :]
            u, _, vt = np.linalg.svd(np.einsum("fi,nfj->nij", local - local.mean(0), world - world.mean(1, keepdims=True)))
            d = np.sign(np.linalg.det(np.einsum("nij,njk->nik", u, vt)))
            fix = np.ones((len(d), 3))
            fix[:, 2] = d
            r = np.einsum("nji,nj,nkj->nik", vt, fix, u)
            self.quat[cab] = _quat_from_mat(r)
        else:
            self.notes.append("the cabinet's rotation is not in the trajectory (drawn upright)")
        self.moving.add(cab)

    def _free_tub(self, tub, contract, ex, disp) -> None:
        m = self.model
        if names.SENSOR_TUB_QUAT in ex:
            self.quat[tub] = np.asarray(ex[names.SENSOR_TUB_QUAT], float)[:, [1, 2, 3, 0]]
        else:
            self.notes.append("the tub's rotation is not in the trajectory (drawn level)")
        if contract.front and "tub_front_pos" in ex and names.SENSOR_TUB_QUAT in ex:
            s = m.site(contract.front).id
            local = m.site_pos[s] if m.site_bodyid[s] == tub else self.data.site_xpos[s] - self.data.xpos[tub]
            self.trans[tub] = np.asarray(ex["tub_front_pos"], float) - _rotate(self.quat[tub], local)
        else:
            self.trans[tub] = self.data.xpos[tub] + disp
            self.notes.append("the tub's motion along the drum axis is not in the trajectory")
        self.moving.add(tub)

    def world(self, body: int) -> tuple[np.ndarray, np.ndarray]:
        """World position (n, 3) and xyzw orientation (n, 4) of a body."""
        p, q = np.zeros((self.n, 3)), np.tile([0.0, 0.0, 0.0, 1.0], (self.n, 1))
        chain = []
        while body > 0:
            chain.append(body)
            body = self.model.body_parentid[body]
        for b in reversed(chain):
            p = p + _rotate(q, self.trans[b])
            q = _quat_mul(q, self.quat[b])
        return p, q

    def site(self, site: int) -> np.ndarray:
        p, q = self.world(self.model.site_bodyid[site])
        return p + _rotate(q, np.broadcast_to(self.model.site_pos[site], p.shape))


def _log_scene(rec, model: mujoco.MjModel, contract, traj, prefix: str) -> list[str]:
    """Static shapes from the MJCF, live body transforms and suspension lines; returns notes for the report."""
    paths = _body_paths(model, prefix)
    world = paths[0]
    rec.log(world, rr.ViewCoordinates.RIGHT_HAND_Z_UP, static=True)
    t = traj.t
    poses = _Poses(model, contract, traj)
    for b in range(1, model.nbody):
        if b in poses.moving:
            rec.send_columns(paths[b], indexes=[_duration(t)],
                             columns=rr.Transform3D.columns(translation=poses.trans[b], quaternion=poses.quat[b]))
        else:
            rec.log(paths[b], rr.Transform3D(translation=poses.trans[b][0], quaternion=poses.quat[b][0]), static=True)
    notes = list(poses.notes)
    skipped = []
    for g in range(model.ngeom):
        shape = _geom_archetype(model, g)
        name = model.geom(g).name or f"geom{g}"
        if shape is None:
            skipped.append(f"{name} ({mujoco.mjtGeom(int(model.geom_type[g])).name})")
            continue
        rec.log(f"{paths[model.geom_bodyid[g]]}/{name}", shape, static=True)
    if skipped:
        notes.append(f"not drawn (no rerun shape): {', '.join(skipped)}")
    # The unbalance marked by a spoke from the hinge axis (drum frame), so the turning is visible.
    drum = model.jnt_bodyid[model.joint(contract.drum_joint).id]
    ub = model.body(contract.unbalance).id
    ub_local = poses.data.xpos[ub] - poses.data.xpos[drum]  # at qpos0, world-aligned drum frame
    rot = np.empty(9)
    mujoco.mju_quat2Mat(rot, poses.data.xquat[drum])
    ub_local = rot.reshape(3, 3).T @ ub_local
    rec.log(f"{paths[drum]}/spoke", rr.LineStrips3D([[[0, 0, 0], ub_local]], colors=[RED], radii=0.004,
                                                     labels=["unbalance"], show_labels=False), static=True)
    # Attachment points in their bodies' frames: anchors (cabinet side) and attachments (tub side).
    elements = {e.name: e for e in contract.elements}
    for side, attr in (("anchors", "cabinet_site"), ("attachments", "tub_site")):
        by_body: dict[int, list[int]] = {}
        for e in traj.elements:
            s = model.site(getattr(elements[e], attr)).id
            by_body.setdefault(int(model.site_bodyid[s]), []).append(s)
        for body, ids in by_body.items():
            rec.log(f"{paths[body]}/{side}", rr.Points3D(model.site_pos[ids], radii=0.012, colors=[(40, 40, 40, 255)],
                                                        labels=[model.site(s).name for s in ids], show_labels=False),
                    static=True)
    # Springs and dampers: line strips between the live end points, coloured by current tension.
    finite = traj.tension[np.isfinite(traj.tension)]
    scale = float(np.max(np.abs(finite))) if finite.size and np.max(np.abs(finite)) > 0 else 1.0
    for j, e in enumerate(traj.elements):
        a = poses.site(model.site(elements[e].cabinet_site).id)
        b = poses.site(model.site(elements[e].tub_site).id)
        tension = traj.tension[:, j]
        width = float(model.tendon_width[model.tendon(e).id]) or 0.006
        rec.log(f"{world}/suspension/{e}", rr.LineStrips3D.from_fields(radii=[width], show_labels=True), static=True)
        rec.send_columns(f"{world}/suspension/{e}", indexes=[_duration(t)],
                         columns=rr.LineStrips3D.columns(
                             strips=np.stack([a, b], axis=1), colors=_diverging(tension, scale),
                             labels=[f"{e} {v:+.0f} N" for v in tension.tolist()]).partition(np.ones(len(t), int)))
    if not traj.ok:
        top = float(poses.data.xpos[1:, 2].max()) + 0.6
        rec.log(f"{world}/status", rr.Points3D([[0.0, 0.0, top]], radii=0.02, colors=[RED],
                                               labels=[f"DIVERGED: {traj.message}"], show_labels=True), static=True)
    return notes


def _window_level(t, y_mm, window, closed: bool) -> float:
    a, b = window
    m = (t >= a - 1e-9) & ((t <= b + 1e-9) if closed else (t < b - 1e-9))
    v = y_mm[m][np.isfinite(y_mm[m])]
    return float(np.max(np.abs(v))) if v.size and np.max(np.abs(v)) > 0 else 1.0


def _log_plots(rec, traj, windows: Windows, prefix: str) -> None:
    t = traj.t
    p = f"{prefix}plots"
    x_mm, z_mm = traj.x * 1e3, traj.z * 1e3
    radial_mm = np.hypot(traj.x, traj.z) * 1e3
    _series(rec, f"{p}/displacement/x", t, x_mm, "x [mm]", [(220, 60, 40)])
    _series(rec, f"{p}/displacement/z", t, z_mm, "z [mm]", [(40, 110, 220)])
    _series(rec, f"{p}/displacement/radial", t, radial_mm, "radial sqrt(x²+z²) [mm]", [(90, 90, 90)])
    # Windows: a bracket (top and bottom line) over each window's time span at its largest excursion.
    t_end = float(t[-1])
    for wname, win, closed, color in (("transient", windows.transient, False, (230, 150, 0)),
                                      ("steady", windows.steady, True, (0, 160, 90))):
        a, b = float(win[0]), min(float(win[1]), t_end)
        level = _window_level(t, radial_mm, win, closed)
        _series(rec, f"{p}/displacement/{wname}_window", [a, b], [[level, -level], [level, -level]],
                [f"{wname} window {a:g}-{b:g} s", f"{wname} window {a:g}-{b:g} s"], [color, color], width=3.0)
    _series(rec, f"{p}/spin/rpm", t, traj.spin / RPM, "drum speed [rpm]", [(40, 110, 220)])
    _series(rec, f"{p}/spin/command", t, traj.spin_command / RPM, "command [rpm]", [(150, 150, 150)], width=1.0)
    _series(rec, f"{p}/force/f_hor", t, traj.f_hor, "f_hor [N]", [(220, 60, 40)])
    _series(rec, f"{p}/force/f_ver", t, traj.f_ver, "f_ver (down +) [N]", [(40, 110, 220)])
    margin = stepping_margin(traj.f_hor, traj.f_ver, traj.machine.machine_mass_kg, traj.machine.friction)
    _series(rec, f"{p}/stepping/margin", t, margin, "stepping margin [N]", [(120, 60, 160)])
    _series(rec, f"{p}/stepping/zero", [float(t[0]), t_end], [0.0, 0.0], "0 = cabinet steps", [RED], width=1.0)
    colors = [(40, 160, 60), (120, 200, 80), (200, 120, 20), (240, 170, 60), (20, 110, 40), (80, 150, 50),
              (150, 80, 10), (190, 130, 40)]
    for j, e in enumerate(traj.elements):
        _series(rec, f"{p}/tension/{e}", t, traj.tension[:, j], f"{e} [N]", [colors[j % len(colors)]])


def _simulation_report(twin, traj, metrics: Metrics, windows: Windows, notes: list[str]) -> str:
    status = "OK" if traj.ok else "DIVERGED"
    out = [f"# Simulation: {status}", ""]
    if not traj.ok:
        out += [f"**DIVERGED**: {traj.message or 'the integration became unstable'}. The metrics are "
                "undefined (NaN) and the plots show the integrator's output, not physics.", ""]
    dt = float(traj.t[1] - traj.t[0]) if len(traj.t) > 1 else float("nan")
    out += [f"Model: `{getattr(twin, 'where', '?')}`, {len(traj.t)} samples every {dt * 1e3:.4g} ms "
            f"({float(traj.t[-1]):.4g} s).", ""]
    out += ["## Design", "", _table({f"{k} [{UNITS[k]}]": v for k, v in traj.design.as_dict().items()}), ""]
    out += ["## Machine", "", _table(traj.machine.as_dict()), ""]
    out += ["## Spin profile", "", _table(traj.profile.as_dict()), ""]
    out += ["## Windows", "", _table({"transient [s]": f"{windows.transient[0]:g} to {windows.transient[1]:g}",
                                      "steady [s]": f"{windows.steady[0]:g} to {windows.steady[1]:g}"}), ""]
    out += ["## Metrics", "", _table({k: getattr(metrics, k) for k in METRIC_KEYS}, ("measure", "value")), ""]
    if notes:
        out += ["3D scene: " + "; ".join(notes) + ".", ""]
    out += ["Colours of the springs and dampers: red pulls, blue pushes, grey is zero "
            "(scale: the largest |tension| of the run)."]
    return "\n".join(out)


def _simulation_views(prefix: str = "", name: str = "Simulation") -> rrb.Container:
    p = f"/{prefix}plots"
    eye = rrb.EyeControls3D(position=[0.0, -3.0, 0.8], look_target=[0.0, 0.0, 0.5], eye_up=[0.0, 0.0, 1.0])
    left = rrb.Vertical(rrb.Spatial3DView(origin=f"/{prefix}world", name="Machine (3D)", eye_controls=eye),
                        rrb.Tabs(rrb.TextDocumentView(origin=f"/{prefix}report", name="Report"),
                                 rrb.TimeSeriesView(origin=f"{p}/tension", name="Element tension [N]")),
                        row_shares=[3, 2])
    right = rrb.Vertical(rrb.TimeSeriesView(origin=f"{p}/displacement", name="Tub displacement [mm]"),
                         rrb.TimeSeriesView(origin=f"{p}/spin", name="Drum speed [rpm]"),
                         rrb.TimeSeriesView(origin=f"{p}/force", name="Cabinet forces [N]"),
                         rrb.TimeSeriesView(origin=f"{p}/stepping", name="Stepping margin [N]"))
    return rrb.Horizontal(left, right, column_shares=[1, 1], name=name)


def _log_simulation(rec, twin, traj, metrics: Metrics, windows: Windows, prefix: str = "") -> None:
    model = twin.compile(traj.design, traj.machine)
    notes = _log_scene(rec, model, twin.contract, traj, prefix)
    _log_plots(rec, traj, windows, prefix)
    rec.log(f"{prefix}report", rr.TextDocument(_simulation_report(twin, traj, metrics, windows, notes),
                                               media_type=rr.MediaType.MARKDOWN), static=True)
    rec.log(f"{prefix}status", rr.TextLog("ok" if traj.ok else f"DIVERGED: {traj.message}",
                                          level="INFO" if traj.ok else "ERROR"), static=True)


def record_simulation(path: str | Path, twin, traj, metrics: Metrics | None = None,
                      windows: Windows | None = None, spawn: bool = False) -> Path:
    """Write one simulated run as a rerun recording (.rrd) and return its path.

    Args:
        path: the .rrd file to write (checked before any work; written atomically).
        twin: the `twin.model.TwinModel` the run came from; the 3D scene is built from its MJCF
            compiled with the run's design and machine.
        traj: the `twin.simulation.Trajectory`.
        metrics: its `twin.metrics.Metrics` (computed from traj and windows when None).
        windows: the transient/steady `Windows` (default `Windows()`), marked on the displacement plot.
        spawn: open the finished file in the rerun viewer.

    Entities (timeline `sim_time`, seconds): `world/...` the body tree of the MJCF (cabinet,
    tub moving with x, z; drum turning, unbalance marked), `world/suspension/<element>` lines
    between live anchor points coloured by tension; `plots/displacement/{x,z,radial}` (mm),
    `plots/displacement/{transient,steady}_window`, `plots/spin/{rpm,command}`,
    `plots/force/{f_hor,f_ver}` (N, f_ver downward +), `plots/stepping/margin` (N),
    `plots/tension/<element>` (N); `report` (markdown: design, machine, profile, windows, metrics;
    a diverged run says DIVERGED), `status` (text log).
    """
    p = check_path(path, "recording")
    windows = windows or Windows()
    metrics = metrics if metrics is not None else compute_metrics(traj, windows)
    label = f"simulation k={traj.design.k:g} c={traj.design.c:g}" + ("" if traj.ok else " DIVERGED")
    bp = rrb.Blueprint(_simulation_views(), rrb.SelectionPanel(state="collapsed"))
    with _Rrd(p, "recording", bp, label) as rec:
        _log_simulation(rec, twin, traj, metrics, windows)
    if spawn:
        open_viewer(p)
    return p


# -- optimisation ----------------------------------------------------------------------------------

def _check_history(history) -> list[dict]:
    if not isinstance(history, Sequence) or isinstance(history, (str, bytes)) or not history:
        raise InputError("optimisation history must be a non-empty list of dicts (one per generation)")
    out = []
    for i, h in enumerate(history):
        h = h.as_dict() if hasattr(h, "as_dict") else h  # twin.optimize.Generation records
        if not isinstance(h, Mapping):
            raise InputError(f"optimisation history[{i}] must be a dict, got {type(h).__name__}")
        missing = [k for k in HISTORY_KEYS if k not in h]
        if missing:
            raise InputError(f"optimisation history[{i}] lacks keys {', '.join(missing)}")
        bd = h["best_design"]
        bd = bd.as_dict() if isinstance(bd, Design) else bd
        if not isinstance(bd, Mapping) or any(f not in bd for f in FIELDS):
            raise InputError(f"optimisation history[{i}]['best_design'] needs keys {' '.join(FIELDS)}")
        out.append({**h, "best_design": {f: float(bd[f]) for f in FIELDS}})
    gens = np.array([h["generation"] for h in out])
    if np.any(np.diff(gens) <= 0):
        raise InputError("optimisation history generations must increase")
    return out


def _per_generation(items, n: int, what: str) -> list | None:
    if items is None:
        return None
    items = list(items)
    if len(items) != n:
        raise InputError(f"{what} has {len(items)} entries but the history has {n} generations")
    return items


PLANES = (("k_c", (0, 1)), ("spring_xs_zs", (2, 3)), ("damper_xd_zd", (4, 5)))


def _check_population(population) -> tuple[list[np.ndarray], list[np.ndarray]]:
    designs, fitness = [], []
    for i, item in enumerate(population):
        try:
            d, f = item
        except (TypeError, ValueError):
            raise InputError(f"population[{i}] must be a pair (designs (n, 6), fitness (n,))") from None
        d, f = np.asarray(d, float), np.asarray(f, float)
        if d.ndim != 2 or d.shape[1] != len(FIELDS) or f.shape != (len(d),):
            raise InputError(f"population[{i}]: designs must be (n, 6) and fitness (n,), got {d.shape} and {f.shape}")
        designs.append(d)
        fitness.append(f)
    return designs, fitness


def _check_pareto(pareto) -> list[np.ndarray]:
    fronts = []
    for i, p in enumerate(pareto):
        p = np.asarray(p, float)
        if p.size == 0:
            p = p.reshape(0, 2)
        if p.ndim != 2 or p.shape[1] != 2:
            raise InputError(f"pareto[{i}] must be an array (n, 2) of objective values, got shape {p.shape}")
        fronts.append(p)
    return fronts


def _range(values: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Per-column finite min and max; a column without spread gets a unit span."""
    v = values[np.all(np.isfinite(values), axis=1)]
    if not len(v):
        return np.zeros(values.shape[1]), np.ones(values.shape[1])
    lo, hi = v.min(axis=0), v.max(axis=0)
    return lo, np.where(hi > lo, hi, lo + 1.0)


def _plane(points: np.ndarray, lo: np.ndarray, hi: np.ndarray) -> np.ndarray:
    """Two columns normalised to [0, 1] over [lo, hi]; y flipped because 2D views point y down."""
    u = (points - lo) / (hi - lo)
    return np.stack([u[:, 0], 1.0 - u[:, 1]], axis=1)


def _unit_box(rec, path: str) -> None:
    rec.log(path, rr.LineStrips2D([[[0, 0], [1, 0], [1, 1], [0, 1], [0, 0]]], colors=[GREY], radii=0.003),
            static=True)


def _log_population(rec, gens, designs, fitness, lo, hi, fit_lo, fit_hi) -> None:
    """Each generation's designs as points in three normalised planes of design space, coloured by fitness."""
    allv = np.concatenate(designs)
    counts = [len(d) for d in designs]
    colors = np.concatenate([_viridis(f, fit_lo, fit_hi) for f in fitness])
    col = rr.TimeColumn(GEN_TIMELINE, sequence=gens)
    for plane, pair in PLANES:
        pair = list(pair)
        _unit_box(rec, f"design_space/{plane}/frame")
        rec.send_columns(f"design_space/{plane}/members", indexes=[col],
                         columns=rr.Points2D.columns(positions=_plane(allv[:, pair], lo[pair], hi[pair]),
                                                     colors=colors, radii=np.full(len(allv), 0.015))
                         .partition(counts))


def _log_pareto(rec, gens, fronts, lo, hi) -> None:
    col = rr.TimeColumn(GEN_TIMELINE, sequence=gens)
    pos = [_plane(f, lo, hi) for f in fronts]
    lines = [p[np.argsort(p[:, 0], kind="stable")] for p in pos]
    red = np.array(RED, np.uint8)
    n = sum(len(f) for f in fronts)
    _unit_box(rec, "pareto/frame")
    rec.send_columns("pareto/front", indexes=[col],
                     columns=rr.Points2D.columns(positions=np.concatenate(pos), radii=np.full(n, 0.015),
                                                 colors=np.tile(red, (n, 1))).partition([len(f) for f in fronts]))
    rec.send_columns("pareto/line", indexes=[col],
                     columns=rr.LineStrips2D.columns(strips=lines, colors=np.tile(red, (len(lines), 1))))


def record_optimization(path: str | Path, history, best_traj=None, best_metrics: Metrics | None = None,
                        twin=None, windows: Windows | None = None, population=None, pareto=None,
                        spawn: bool = False, objective_names: Sequence[str] = ("objective 1", "objective 2")) -> Path:
    """Write a GA run as a rerun recording (.rrd) on the `generation` timeline; return its path.

    Args:
        path: the .rrd file to write (checked before any work; written atomically).
        history: list of plain dicts, one per generation, in increasing `generation` order, keys
            `generation` (int), `best_fitness`, `mean_fitness`, `total_fitness` (floats, this
            generation's population), `dead` (int, members with fitness 0: diverged or stepping),
            `evaluations` (int, cumulative simulations so far) and `best_design` (dict with
            k c xs zs xd zd in SI units, or a `Design`: the best design so far).
        best_traj, best_metrics, twin, windows: the best design's `Trajectory`, its `Metrics`
            (computed when None), the `TwinModel` and `Windows`; with best_traj (which needs twin)
            its full simulation recording (as `record_simulation`) is added under `best/` on the
            `sim_time` timeline.
        population: optional list, one entry per history row, of `(designs, fitness)` with
            designs an array (n, 6) in k c xs zs xd zd order (SI) and fitness an array (n,).
        pareto: optional list, one entry per history row, of arrays (n, 2): the objective values
            of that generation's Pareto front (NSGA-II).
        spawn: open the finished file in the rerun viewer.
        objective_names: names of the two Pareto objectives, for the view title.

    Entities: `fitness/{best,mean}`, `fitness_total`, `population/{dead,evaluations}`,
    `best_design/{k,c,lengths}` (N/m, N s/m, mm), `design_space/<plane>/members` (points in the
    planes k-c, xs-zs, xd-zd normalised to the range the population covered, larger is up,
    viridis by fitness, dead members grey), `pareto/{front,line}` (normalised the same way),
    `report`; with best_traj everything of `record_simulation` under `best/`.
    """
    hist = _check_history(history)
    n = len(hist)
    population = _per_generation(population, n, "population")
    pareto = _per_generation(pareto, n, "pareto")
    if best_traj is not None and twin is None:
        raise InputError("record_optimization: best_traj needs twin (the TwinModel it was simulated with)")
    objective_names = tuple(objective_names)
    if len(objective_names) != 2:
        raise InputError(f"objective_names must name 2 objectives, got {len(objective_names)}")
    check = check_path(path, "recording")
    gens = np.array([int(h["generation"]) for h in hist])
    best = np.array([h["best_fitness"] for h in hist], float)
    bd = np.array([[h["best_design"][f] for f in FIELDS] for h in hist])

    opt_views = [rrb.Vertical(rrb.TimeSeriesView(origin="/fitness", name="Fitness: best and mean"),
                              rrb.TimeSeriesView(origin="/fitness_total", name="Total fitness"),
                              rrb.TimeSeriesView(origin="/population", name="Dead members, evaluations")),
                 rrb.Vertical(rrb.TimeSeriesView(origin="/best_design/k", name="Best k [N/m]"),
                              rrb.TimeSeriesView(origin="/best_design/c", name="Best c [N s/m]"),
                              rrb.TimeSeriesView(origin="/best_design/lengths", name="Best xs zs xd zd [mm]"))]
    spatial, notes = [], []
    if population is not None:
        designs, fitness = _check_population(population)
        lo, hi = _range(np.concatenate(designs))
        allf = np.concatenate(fitness)
        alive = allf[np.isfinite(allf) & (allf > 0)]
        fit_lo, fit_hi = (float(alive.min()), float(alive.max())) if alive.size else (0.0, 1.0)
        for plane, pair in PLANES:
            title = " vs ".join(f"{FIELDS[g]} {lo[g]:.4g}-{hi[g]:.4g} {UNITS[FIELDS[g]]}" for g in pair)
            spatial.append(rrb.Spatial2DView(origin=f"/design_space/{plane}", name=f"Population: {title}"))
            notes.append(title)
    if pareto is not None:
        fronts = _check_pareto(pareto)
        p_lo, p_hi = _range(np.concatenate(fronts))
        title = " vs ".join(f"{nm} {a:.4g}-{b:.4g}" for nm, a, b in zip(objective_names, p_lo, p_hi))
        spatial.append(rrb.Spatial2DView(origin="/pareto", name=f"Pareto front: {title}"))
    if spatial:
        opt_views.append(rrb.Vertical(*spatial))
    tabs = [rrb.Horizontal(*opt_views, name="Optimisation"), rrb.TextDocumentView(origin="/report", name="Report")]
    if best_traj is not None:
        tabs.append(_simulation_views("best/", name="Best design"))
    bp = rrb.Blueprint(rrb.Tabs(*tabs), rrb.SelectionPanel(state="collapsed"))

    with _Rrd(check, "recording", bp, f"optimisation, {n} generations") as rec:
        def seq(path_, values, labels, colors):
            _series(rec, path_, gens, values, labels, colors, timeline=GEN_TIMELINE)

        seq("fitness/best", best, "best fitness", [(220, 60, 40)])
        seq("fitness/mean", [h["mean_fitness"] for h in hist], "mean fitness", [(40, 110, 220)])
        seq("fitness_total", [h["total_fitness"] for h in hist], "total fitness", [(90, 90, 90)])
        seq("population/dead", [h["dead"] for h in hist], "dead members", [RED])
        seq("population/evaluations", [h["evaluations"] for h in hist], "evaluations (cumulative)", [GREY])
        seq("best_design/k", bd[:, 0], "k [N/m]", [(40, 160, 60)])
        seq("best_design/c", bd[:, 1], "c [N s/m]", [(200, 120, 20)])
        seq("best_design/lengths", bd[:, 2:] * 1e3, [f"{f} [mm]" for f in FIELDS[2:]],
            [(40, 160, 60), (120, 200, 80), (200, 120, 20), (240, 170, 60)])
        if population is not None:
            _log_population(rec, gens, designs, fitness, lo, hi, fit_lo, fit_hi)
        if pareto is not None:
            _log_pareto(rec, gens, fronts, p_lo, p_hi)
        last = hist[-1]
        report = [f"# Optimisation: {n} generations ({gens[0]} to {gens[-1]})", "",
                  _table({"best fitness (last)": last["best_fitness"], "mean fitness (last)": last["mean_fitness"],
                          "total fitness (last)": last["total_fitness"], "dead members (last)": last["dead"],
                          "evaluations": last["evaluations"]}), "",
                  "## Best design", "",
                  _table({f"{k} [{UNITS[k]}]": v for k, v in last["best_design"].items()}), ""]
        if notes:
            report += ["Population planes are normalised to the range the population covered (larger is up): "
                       + "; ".join(notes) + f". Colour: viridis by fitness ({fit_lo:.4g} to {fit_hi:.4g}), "
                       "dead members grey.", ""]
        if best_traj is not None:
            w = windows or Windows()
            m = best_metrics if best_metrics is not None else compute_metrics(best_traj, w)
            _log_simulation(rec, twin, best_traj, m, w, prefix="best/")
            report += ["The best design's full simulation is in the tab *Best design* (timeline `sim_time`)."
                       + ("" if best_traj.ok else " It DIVERGED."), ""]
        rec.log("report", rr.TextDocument("\n".join(report), media_type=rr.MediaType.MARKDOWN), static=True)
    if spawn:
        open_viewer(check)
    return check


# -- measurement -----------------------------------------------------------------------------------

def _vector(a, n: int | None, what: str, finite: bool = False) -> np.ndarray:
    v = np.asarray(a, float)
    if v.ndim != 1 or (n is not None and len(v) != n):
        raise InputError(f"{what} must be a 1-D array of {n if n is not None else 'n'} samples, got shape {v.shape}")
    if finite and not np.all(np.isfinite(v)):
        raise InputError(f"{what} has non-finite values")
    return v


def _check_times(t, what: str) -> np.ndarray:
    t = _vector(t, None, what, finite=True)
    if len(t) < 2 or np.any(np.diff(t) <= 0):
        raise InputError(f"{what} must hold at least 2 strictly increasing times")
    return t


def _check_reference(ref, what: str) -> dict | None:
    if ref is None:
        return None
    if not isinstance(ref, Mapping) or "t" not in ref:
        raise InputError(f"{what} must be a dict with key t and any of x, z, rpm")
    unknown = sorted(set(ref) - {"t", "x", "z", "rpm"})
    if unknown:
        raise InputError(f"{what} has unknown keys {', '.join(unknown)}; expected t, x, z, rpm")
    t = _check_times(ref["t"], f"{what}['t']")
    out = {"t": t}
    for k in ("x", "z", "rpm"):
        if ref.get(k) is not None:
            out[k] = _vector(ref[k], len(t), f"{what}[{k!r}]")
    if len(out) == 1:
        raise InputError(f"{what} needs at least one of x, z, rpm")
    return out


def _rms_against(t, est, ref_t, ref_v) -> float:
    """RMS of est - ref over the samples where both exist (ref interpolated onto t inside its span)."""
    inside = (t >= ref_t[0]) & (t <= ref_t[-1])
    r = np.interp(t[inside], ref_t, ref_v)
    d = est[inside] - r
    d = d[np.isfinite(d)]
    return float(np.sqrt(np.mean(d * d))) if d.size else float("nan")


def record_measurement(path: str | Path, t, acc_raw, acc_filtered, x_est, z_est, rpm_est,
                       truth: Mapping | None = None, twin_prediction: Mapping | None = None,
                       spawn: bool = False) -> Path:
    """Write an accelerometer estimate (and what to compare it with) as a rerun recording (.rrd).

    Args:
        path: the .rrd file to write (checked before any work; written atomically).
        t: sample times (n,) in s, finite, strictly increasing.
        acc_raw, acc_filtered: accelerometer (n, 3) in m/s^2 (x, y, z), as measured and filtered.
        x_est, z_est: estimated tub displacement (n,) in m (NaN allowed where there is none).
        rpm_est: estimated drum speed (n,) in rpm, NaN where the estimate is invalid.
        truth, twin_prediction: optional dicts with key `t` (their own times, s) and any of
            `x`, `z` (m) and `rpm`, each the length of their `t`: the true motion (synthetic data)
            and the twin's simulated prediction, drawn beside the estimate.
        spawn: open the finished file in the rerun viewer.

    Entities (timeline `time`, s): `acc/{x,y,z}/{raw,filtered}` (m/s^2),
    `displacement/{x,z}/{estimate,truth,twin}` (mm), `spin/{estimate,truth,twin}` (rpm), `report`
    (sample counts and RMS errors of the estimate against truth and twin).
    """
    t = _check_times(t, "t")
    n = len(t)
    acc = {}
    for name, a in (("acc_raw", acc_raw), ("acc_filtered", acc_filtered)):
        a = np.asarray(a, float)
        if a.shape != (n, 3):
            raise InputError(f"{name} must have shape ({n}, 3) (m/s^2, x y z), got {a.shape}")
        acc[name] = a
    est = {"x": _vector(x_est, n, "x_est"), "z": _vector(z_est, n, "z_est"), "rpm": _vector(rpm_est, n, "rpm_est")}
    refs = {"truth": _check_reference(truth, "truth"), "twin": _check_reference(twin_prediction, "twin_prediction")}
    check = check_path(path, "recording")
    tl = MEAS_TIMELINE
    acc_views = [rrb.TimeSeriesView(origin=f"/acc/{ax}", name=f"Acceleration {ax} [m/s²]") for ax in "xzy"]
    est_views = [rrb.TimeSeriesView(origin="/displacement/x", name="Displacement x [mm]"),
                 rrb.TimeSeriesView(origin="/displacement/z", name="Displacement z [mm]"),
                 rrb.TimeSeriesView(origin="/spin", name="Drum speed [rpm]")]
    bp = rrb.Blueprint(rrb.Horizontal(rrb.Vertical(*acc_views, rrb.TextDocumentView(origin="/report", name="Report")),
                                      rrb.Vertical(*est_views), column_shares=[1, 1]),
                       rrb.SelectionPanel(state="collapsed"))
    ref_colors = {"estimate": (220, 60, 40), "truth": (40, 40, 40), "twin": (40, 110, 220)}
    with _Rrd(check, "recording", bp, f"measurement, {n} samples") as rec:
        for j, ax in enumerate("xyz"):
            _series(rec, f"acc/{ax}/raw", t, acc["acc_raw"][:, j], f"a{ax} raw", [(170, 170, 170)], tl, width=1.0)
            _series(rec, f"acc/{ax}/filtered", t, acc["acc_filtered"][:, j], f"a{ax} filtered", [(220, 60, 40)], tl)
        rows = {"samples": n, "duration [s]": float(t[-1] - t[0]),
                "sample rate [Hz]": float((n - 1) / (t[-1] - t[0])),
                "valid rpm estimates": int(np.isfinite(est["rpm"]).sum())}
        for q, scale, unit, base in (("x", 1e3, "mm", "displacement/x"), ("z", 1e3, "mm", "displacement/z"),
                                     ("rpm", 1.0, "rpm", "spin")):
            _series(rec, f"{base}/estimate", t, est[q] * scale, f"{q} estimate [{unit}]", [ref_colors["estimate"]], tl)
            for rname, ref in refs.items():
                if ref is not None and q in ref:
                    _series(rec, f"{base}/{rname}", ref["t"], ref[q] * scale, f"{q} {rname} [{unit}]",
                            [ref_colors[rname]], tl, width=1.0)
                    rows[f"RMS {q} estimate - {rname} [{unit}]"] = _rms_against(t, est[q], ref["t"], ref[q]) * scale
        report = ["# Measurement: estimate from the accelerometer", "", _table(rows), "",
                  "Raw acceleration grey, filtered red; estimates red, truth black, twin prediction blue. "
                  "RMS errors use the reference interpolated onto the measurement times, where both are valid."]
        rec.log("report", rr.TextDocument("\n".join(report), media_type=rr.MediaType.MARKDOWN), static=True)
    if spawn:
        open_viewer(check)
    return check


# -- reading back ----------------------------------------------------------------------------------

class RecordingReader:
    """A finished .rrd read back with rerun's own reader: entity paths, series, texts, blueprints."""

    def __init__(self, path: str | Path):
        p = Path(path)
        if not p.is_file():
            raise InputError(f"recording {str(p)!r} not found")
        self.path = p
        self._reader = RrdReader(str(p))
        self.chunks = self._reader.stream().to_chunks()

    @property
    def recordings(self):
        return self._reader.recordings()

    @property
    def blueprints(self):
        return self._reader.blueprints()

    def blueprint_chunks(self):
        return self._reader.stream(store=self._reader.blueprints()[0]).to_chunks()

    def view_names(self) -> set[str]:
        """Display names of the views and containers in the stored blueprint."""
        out = set()
        for c in self.blueprint_chunks():
            rb = c.to_record_batch()
            for n in rb.schema.names:
                if n.endswith("display_name"):
                    out.update(v for row in rb.column(n).to_pylist() for v in (row or []))
        return out

    @property
    def entities(self) -> set[str]:
        return {c.entity_path for c in self.chunks}

    def _batches(self, entity: str, static: bool):
        path = entity if entity.startswith("/") else f"/{entity}"
        for c in self.chunks:
            if c.entity_path == path and c.is_static == static:
                yield c.to_record_batch()

    def column(self, entity: str, component: str, timeline: str):
        """(times, rows) of a temporal component, e.g. ("plots/displacement/x", "Scalars:scalars", "sim_time").

        Times are seconds for duration timelines and integers for sequence timelines, sorted;
        rows are one numpy array per logged row (a batch of values).
        """
        ts, rows = [], []
        for rb in self._batches(entity, static=False):
            names_ = rb.schema.names
            col = [n for n in names_ if n.endswith(component)]
            if not col or timeline not in names_:
                continue
            tc = rb.column(timeline)
            scale = 1e-9 if pa.types.is_duration(tc.type) else 1
            ts.append(tc.cast(pa.int64()).to_numpy() * scale)
            rows += [np.asarray(v) if v is not None else None for v in rb.column(col[0]).to_pylist()]
        if not ts:
            raise KeyError(f"no {component} on timeline {timeline} at {entity} in {self.path}")
        t = np.concatenate(ts)
        order = np.argsort(t, kind="stable")
        return t[order], [rows[i] for i in order]

    def series(self, entity: str, timeline: str = SIM_TIMELINE) -> tuple[np.ndarray, np.ndarray]:
        """(t, values) of a Scalars entity: values (n,) for one series, (n, k) for k series."""
        t, rows = self.column(entity, "Scalars:scalars", timeline)
        v = np.stack(rows)
        return t, (v[:, 0] if v.shape[1] == 1 else v)

    def static(self, entity: str, component: str) -> list:
        """The static value(s) of a component, e.g. ("report", "TextDocument:text")."""
        out = []
        for rb in self._batches(entity, static=True):
            col = [n for n in rb.schema.names if n.endswith(component)]
            if col:
                out += rb.column(col[0]).to_pylist()
        if not out:
            raise KeyError(f"no static {component} at {entity} in {self.path}")
        return out

    def text(self, entity: str = "report") -> str:
        """A static TextDocument's text (the last one logged)."""
        v = self.static(entity, "TextDocument:text")[-1]
        return v[0] if isinstance(v, list) else v


def read_series(path: str | Path, entity: str, timeline: str = SIM_TIMELINE) -> tuple[np.ndarray, np.ndarray]:
    """(t, values) of one Scalars entity of a recording (see `RecordingReader.series`)."""
    return RecordingReader(path).series(entity, timeline)


# -- the safe-speed envelope (self-contained: rerun code for twin.envelope) --------------------------

ENVELOPE_TIMELINE = "top_speed_rpm"


def record_envelope(path: str | Path, env, spawn: bool = False) -> Path:
    """Write a twin.envelope.Envelope as a recording on the `top_speed_rpm` timeline; return its path.

    Entities: `envelope/margin` and `envelope/excursion` (one series per unbalance mass over the
    top speed; N, mm), `envelope/clearance` (mm), `envelope/heatmap` (an image: rows are the
    unbalance masses, heaviest on top, columns the speeds; blue holds, red steps, unsafe points
    darkened), `report` (the highest safe speed per mass and the definitions).
    """
    check = check_path(path, "recording")
    masses, rpms = np.asarray(env.masses_kg), np.asarray(env.rpms)
    labels = [f"{mu:g} kg" for mu in masses]
    colors = [tuple(int(c) for c in row[:3]) for row in _viridis(np.linspace(1.0, 2.0, len(masses)), 1.0, 2.0)]
    bp = rrb.Blueprint(
        rrb.Horizontal(rrb.Vertical(rrb.TimeSeriesView(origin="/envelope/margin", name="Stepping margin [N] vs rpm"),
                                    rrb.TimeSeriesView(origin="/envelope/excursion_mm",
                                                       name="Largest tub excursion [mm] vs rpm")),
                       rrb.Vertical(rrb.Spatial2DView(origin="/envelope/heatmap", name="Margin: mass (rows) x rpm"),
                                    rrb.TextDocumentView(origin="/report", name="Safe speeds"))),
        rrb.TimePanel(timeline=ENVELOPE_TIMELINE), rrb.SelectionPanel(state="collapsed"))
    speed = [rr.TimeColumn(ENVELOPE_TIMELINE, sequence=np.round(rpms).astype(np.int64))]
    margin, excursion, safe = env.margin_N, env.excursion_mm, env.safe
    with _Rrd(check, "recording", bp, f"safe-speed envelope, {len(masses)} x {len(rpms)}") as rec:
        for entity, grid, extra in (("envelope/margin", margin, None),
                                    ("envelope/excursion_mm", excursion, env.clearance_mm)):
            names_ = labels + ([f"clearance {extra:g} mm"] if extra is not None else [])
            values = grid.T if extra is None else np.column_stack([grid.T, np.full(len(rpms), extra)])
            rec.log(entity, rr.SeriesLines(names=names_, colors=colors + ([GREY[:3]] if extra is not None else []),
                                           widths=[1.5] * len(names_)), static=True)
            rec.send_columns(entity, indexes=speed, columns=rr.Scalars.columns(scalars=values))
        cell = 16
        scale = float(np.nanmax(np.abs(margin))) or 1.0
        rgba = _diverging(-margin[::-1], scale)  # holding (margin > 0) blue, stepping red
        rgba[..., :3] = np.where(safe[::-1, :, None], rgba[..., :3], rgba[..., :3] * 0.45)
        image = np.repeat(np.repeat(rgba[..., :3], cell, axis=0), cell, axis=1).astype(np.uint8)
        rec.log("envelope/heatmap", rr.Image(image), static=True)
        rows = ["| unbalance (kg) | highest safe speed (rpm) | unsafe below it (rpm) |", "|---|---|---|"]
        rows += [f"| {mu:g} | {'none' if top is None else f'{top:.0f}'} | {', '.join(f'{r:.0f}' for r in gaps)} |"
                 for mu, top, gaps in zip(masses, env.max_safe_rpm, env.unsafe_below_rpm)]
        text = [f"# Safe-speed envelope", "", "Design: " + ", ".join(f"{k} = {v:.6g}" for k, v in env.design.items()),
                "", *rows, "", f"Clearance {env.clearance_mm:g} mm ({env.clearance_source}). A point is safe when its "
                "run is ok, the stepping criterion holds (on feet: the cabinet did not walk) and the tub's largest "
                "excursion stays within the clearance; the highest safe speed is the largest grid speed whose run (a "
                "whole spin-up to it) is safe. Heat map: rows are the masses (heaviest on top), columns the speeds; blue "
                "holds, red steps, unsafe points darkened."]
        rec.log("report", rr.TextDocument("\n".join(text), media_type=rr.MediaType.MARKDOWN), static=True)
    if spawn:
        open_viewer(check)
    return check
