"""The 3D scene of a run: the MJCF body tree as rerun shapes, bodies moving with the trajectory,
springs and dampers as lines coloured by their tension, and the eye that frames the machine."""

from __future__ import annotations

import itertools
import math

import mujoco
import numpy as np
import rerun as rr
import rerun.blueprint as rrb

from twin.core import names
from twin.recording.files import BLUE, GREY, RED, duration_column

FOV_Y = math.radians(55.0)  # the vertical field of view of rerun's 3D eye (re_view_spatial DEFAULT_FOV_Y)
FILL = 0.8  # share of the view's height the machine's extent takes (or of its width, if wider than tall)
ELEVATION = math.radians(12.0)  # the eye a little above the machine's centre, so the tops show


def diverging_colors(v: np.ndarray, scale: float) -> np.ndarray:
    """RGBA per value: blue (pushing, -scale) through grey (0) to red (pulling, +scale)."""
    s = np.clip(np.nan_to_num(v / scale), -1.0, 1.0)[..., None]
    grey, red, blue = (np.array(c[:3], float) for c in (GREY, RED, BLUE))
    rgb = np.where(s >= 0, grey + s * (red - grey), grey - s * (blue - grey))
    return np.concatenate([rgb, np.full(s.shape, 255.0)], axis=-1).astype(np.uint8)



def _quat_xyzw(wxyz) -> np.ndarray:
    w, x, y, z = np.asarray(wxyz, float)
    return np.array([x, y, z, w])


def _quat_mul(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Hamilton product of xyzw quaternions (broadcasting over leading axes)."""
    ax, ay, az, aw = np.moveaxis(a, -1, 0)
    bx, by, bz, bw = np.moveaxis(b, -1, 0)
    return np.stack([aw * bx + ax * bw + ay * bz - az * by, aw * by - ax * bz + ay * bw + az * bx,
                     aw * bz + ax * by - ay * bx + az * bw, aw * bw - ax * bx - ay * by - az * bz], axis=-1)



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
    `tub_front_pos` site (else its start plus (x, 0, z)); a free cabinet takes `cabinet_pos` (its
    centre of mass) and `cabinet_quat`, else the orientation that best fits its feet (`foot_*_pos`);
    the drum turns by its hinge angle.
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
            rest = list(getattr(traj, "rest_offset", ()) or ())  # the rest pose, per tub joint (xml rest lengths)
            for k, j in enumerate(range(model.body_jntadr[tub], model.body_jntadr[tub] + model.body_jntnum[tub])):
                if int(model.jnt_type[j]) != int(mujoco.mjtJoint.mjJNT_SLIDE):
                    continue
                axis = rot.reshape(3, 3) @ model.jnt_axis[j]  # parent frame
                offset = rest[k] if k < len(rest) else 0.0
                shift += (disp @ axis + offset)[:, None] * axis  # the slide coordinate is the displacement along it
            self.trans[tub] = model.body_pos[tub] + shift
            if contract.tub_rotates:  # a roll hinge: the tub's world orientation, as the run measured it
                if names.SENSOR_TUB_QUAT in ex:
                    self.quat[tub] = np.asarray(ex[names.SENSOR_TUB_QUAT], float)[:, [1, 2, 3, 0]]
                else:
                    self.notes.append("the tub's roll is not in the trajectory (drawn level)")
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
        if names.SENSOR_CABINET_QUAT in ex:  # the cabinet's orientation, as the run measured it
            self.quat[cab] = np.asarray(ex[names.SENSOR_CABINET_QUAT], float)[:, [1, 2, 3, 0]]
        elif len(feet) >= 3:  # orthogonal Procrustes of the feet: the cabinet's rocking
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
        # cabinet_pos is the cabinet's centre of mass: its frame's origin lies back from it by ipos
        self.trans[cab] = self.trans[cab] - _rotate(self.quat[cab], np.broadcast_to(m.body_ipos[cab], (self.n, 3)))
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


def extent(model: mujoco.MjModel) -> tuple[np.ndarray, np.ndarray]:
    """World bounding box (lo, hi) of the drawn machine at the model's rest pose: every geom but
    planes (a floor plane is drawn at its render size, which says nothing about the machine)."""
    data = mujoco.MjData(model)
    mujoco.mj_kinematics(model, data)
    signs = np.array(list(itertools.product((-1.0, 1.0), repeat=3)))
    pts = [data.geom_xpos[g] + (model.geom_aabb[g, :3] + signs * model.geom_aabb[g, 3:])
           @ data.geom_xmat[g].reshape(3, 3).T
           for g in range(model.ngeom) if model.geom_type[g] != mujoco.mjtGeom.mjGEOM_PLANE]
    if not pts:  # nothing but planes: the bodies' positions, half a metre around them
        pts = [data.xpos[1:] - 0.5, data.xpos[1:] + 0.5] if model.nbody > 1 else [np.array([[-0.5] * 3, [0.5] * 3])]
    p = np.concatenate(pts)
    return p.min(axis=0), p.max(axis=0)


def eye_of(model: mujoco.MjModel) -> dict[str, list[float]]:
    """The 3D view's eye, as data: from the front (-y, looking +y, z up), slightly above, at the
    distance where the machine's extent fills FILL of the view (its front face counted, not its centre)."""
    lo, hi = extent(model)
    centre, size = (lo + hi) / 2, hi - lo
    half = max(size[0], size[2]) / 2  # seen from the front: width x, height z
    d = size[1] / 2 + half / (FILL * math.tan(FOV_Y / 2))
    position = centre + d * np.array([0.0, -math.cos(ELEVATION), math.sin(ELEVATION)])
    return {"position": position.tolist(), "look_target": centre.tolist(), "eye_up": [0.0, 0.0, 1.0]}


def eye_controls(eye_data) -> rrb.EyeControls3D:
    """A 3D view's eye from `eye_of`'s data."""
    return rrb.EyeControls3D(position=eye_data["position"], look_target=eye_data["look_target"],
                             eye_up=eye_data["eye_up"])


def eye(model: mujoco.MjModel) -> rrb.EyeControls3D:
    """The 3D view's eye framed on the machine (`eye_of`)."""
    return eye_controls(eye_of(model))


def log_scene(rec, model: mujoco.MjModel, contract, traj, prefix: str, timeline: str,
              rest_at: tuple[str, int] | None = None) -> list[str]:
    """Static shapes from the MJCF, live body transforms and suspension lines on `timeline`;
    returns notes for the report. `rest_at` (a sequence timeline and a value) logs the run's
    first pose there too, so that a view on that timeline shows the machine in place, at rest."""
    paths = _body_paths(model, prefix)
    world = paths[0]
    rec.log(world, rr.ViewCoordinates.RIGHT_HAND_Z_UP, static=True)
    t = traj.t

    def send(path: str, columns) -> None:  # columns(rows): the component columns of those samples
        rec.send_columns(path, indexes=[duration_column(t, timeline)], columns=columns(slice(None)))
        if rest_at is not None:
            rec.send_columns(path, indexes=[rr.TimeColumn(rest_at[0], sequence=[rest_at[1]])],
                             columns=columns(slice(0, 1)))

    poses = _Poses(model, contract, traj)
    for b in range(1, model.nbody):
        if b in poses.moving:
            send(paths[b], lambda s: rr.Transform3D.columns(translation=poses.trans[b][s], quaternion=poses.quat[b][s]))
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
    # Each carries its force as a label, not drawn: neighbours' labels overlap (washer3d's front
    # and rear pairs coincide seen from the front); the tension chart plots them.
    finite = traj.tension[np.isfinite(traj.tension)]
    scale = float(np.max(np.abs(finite))) if finite.size and np.max(np.abs(finite)) > 0 else 1.0
    for j, e in enumerate(traj.elements):
        a = poses.site(model.site(elements[e].cabinet_site).id)
        b = poses.site(model.site(elements[e].tub_site).id)
        tension = traj.tension[:, j]
        width = float(model.tendon_width[model.tendon(e).id]) or 0.006
        rec.log(f"{world}/suspension/{e}", rr.LineStrips3D.from_fields(radii=[width], show_labels=False), static=True)
        strips, colors = np.stack([a, b], axis=1), diverging_colors(tension, scale)
        labels = np.array([f"{e} {v:+.0f} N" for v in tension.tolist()])
        send(f"{world}/suspension/{e}", lambda s: rr.LineStrips3D.columns(
            strips=strips[s], colors=colors[s], labels=labels[s]).partition(np.ones(len(strips[s]), int)))
    if not traj.ok:
        lo, hi = extent(model)
        top = [(lo[0] + hi[0]) / 2, (lo[1] + hi[1]) / 2, hi[2] + 0.05]  # just above the machine, inside the frame
        rec.log(f"{world}/status", rr.Points3D([top], radii=0.02, colors=[RED],
                                               labels=[f"DIVERGED: {traj.message}"], show_labels=True), static=True)
    return notes
