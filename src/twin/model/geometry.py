"""The drawn geometry a design is laid out from: each element's tub site and anchor at qpos0, the
frame every movable anchor site lives in (so a world position becomes what the spec and the
compiled model hold), the tub's pose and tilt, and where the unbalance sits on the drum."""

from __future__ import annotations

import dataclasses
import math

import mujoco
import numpy as np

from twin.core.errors import ModelError
from twin.model import variables as variables_mod
from twin.model.contract import Contract
from twin.model.files import one_line


@dataclasses.dataclass(frozen=True)
class AnchorFrame:
    """Where an anchor site lives: how a world position maps onto what the spec and the compiled model
    hold (a site may sit in a bracket body, a moved or rotated body, or a <frame>): each holds the
    site's pos as origin + axes @ pos in the world at qpos0."""

    spec_origin: np.ndarray  # the spec pos's frame (its <frame>, else its body) in the world
    spec_axes: np.ndarray  # that frame's world rotation (columns: its axes)
    body_origin: np.ndarray  # the site's body in the world (the compiled model holds pos in its frame)
    body_axes: np.ndarray
    frame_in_body: tuple[np.ndarray, np.ndarray] | None = None  # a <frame>'s pos and rotation (9) in its body

    def spec_pos_for(self, world: np.ndarray) -> np.ndarray:
        if self.spec_axes is self.body_axes:  # no <frame>: the same arithmetic as the compiled model's
            return self.body_pos_for(world)
        return np.linalg.solve(self.spec_axes, world - self.spec_origin)

    def body_pos_for(self, world: np.ndarray) -> np.ndarray:
        if self.frame_in_body is not None:  # the compiler's own arithmetic on the spec's pos: bit for bit
            pos, mat = self.frame_in_body
            out = np.zeros(3)
            mujoco.mju_mulMatVec3(out, mat, self.spec_pos_for(world))
            return pos + out
        return self.body_axes.T @ (world - self.body_origin)


@dataclasses.dataclass(frozen=True)
class Geometry:
    """World positions at qpos0 that a design is laid out from."""

    tub_sites: dict[str, np.ndarray]
    cabinet_sites: dict[str, np.ndarray]
    anchors: dict[str, AnchorFrame]  # by cabinet site name, for the sites a design may move
    cabinet_pos: np.ndarray
    cabinet_mat: np.ndarray
    tub_pos: np.ndarray
    tub_quat: np.ndarray  # world orientation of the tub body

    def vectors(self) -> dict[str, np.ndarray]:
        """Each element's vector from its tub site to its cabinet anchor, as drawn."""
        return {e: self.cabinet_sites[e] - self.tub_sites[e] for e in self.tub_sites}

    @property
    def tilt(self) -> float | None:
        """The tub's drawn tilt about x (rad, front up > 0), None when it is turned about another axis too."""
        w, x, y, z = self.tub_quat
        if abs(y) > 1e-12 or abs(z) > 1e-12:
            return None
        return 2.0 * math.atan2(x, w)


def rot_x(angle: float) -> np.ndarray:
    """The rotation matrix about x by angle (rad)."""
    c, s = math.cos(angle), math.sin(angle)
    return np.array([[1.0, 0.0, 0.0], [0.0, c, -s], [0.0, s, c]])


def quat_x(angle: float) -> np.ndarray:
    """The unit quaternion of a turn about x by angle (rad)."""
    return np.array([math.cos(angle / 2), math.sin(angle / 2), 0.0, 0.0])


def _site_xpos(model: mujoco.MjModel, sites: list[str]) -> tuple[mujoco.MjData, np.ndarray]:
    data = mujoco.MjData(model)
    mujoco.mj_kinematics(model, data)
    return data, np.array([data.site(s).xpos for s in sites]).reshape(len(sites), 3)


def geometry(spec: mujoco.MjSpec, model: mujoco.MjModel, c: Contract, where: str) -> Geometry:
    """The drawn positions, and the frame of every anchor site an anchor variable may move: its body's
    pose at qpos0, and for a site in a <frame>, the frame's, found by moving the site's spec pos one
    unit along each axis and compiling (nested frames and angle conventions are the compiler's to
    resolve, not twin's)."""
    data = mujoco.MjData(model)
    mujoco.mj_kinematics(model, data)
    moved = {t.element for v in c.variables for t in v.targets if t.attr in variables_mod.ANCHORS}
    if any(t.kind == "tilt" for v in c.variables for t in v.targets):  # a tilt moves every anchor
        moved = {e.name for e in c.elements}
    sites = sorted({e.cabinet_site for e in c.elements if e.name in moved})
    anchors = {}
    if sites:
        framed = [s for s in sites if spec.site(s).frame is not None]
        pos0 = {s: np.array(spec.site(s).pos, float) for s in framed}
        axes = {s: np.zeros((3, 3)) for s in framed}
        for i in range(3 if framed else 0):  # a site in a <frame>: its frame found by moving it
            for s in framed:
                spec.site(s).pos = pos0[s] + np.eye(3)[i]
            try:
                _, xpos = _site_xpos(spec.compile(), framed)
            except Exception as e:
                raise ModelError(f"{where}: cannot compile MJCF with an anchor moved: {one_line(e)}") from None
            for k, s in enumerate(framed):
                axes[s][:, i] = xpos[k] - data.site(s).xpos
            for s in framed:
                spec.site(s).pos = pos0[s]
        for s in sites:
            b = int(model.site_bodyid[model.site(s).id])
            body_origin, body_axes = data.xpos[b].copy(), data.xmat[b].reshape(3, 3).copy()
            if s in framed:
                origin = data.site(s).xpos - axes[s] @ pos0[s]
                site, in_body = spec.site(s), None
                if (site.frame.frame is None and site.alt.type == mujoco.mjtOrientation.mjORIENTATION_QUAT
                        and np.array_equal(site.quat, [1, 0, 0, 0])):  # the site's compiled quat is its frame's
                    mat = np.zeros(9)
                    mujoco.mju_quat2Mat(mat, model.site_quat[model.site(s).id])
                    in_body = (np.array(site.frame.pos, float), mat)
                anchors[s] = AnchorFrame(origin, axes[s], body_origin, body_axes, in_body)
            else:
                anchors[s] = AnchorFrame(body_origin, body_axes, body_origin, body_axes)
    cab, tub = model.body(c.cabinet).id, model.body(c.tub).id
    return Geometry(
        tub_sites={e.name: data.site(e.tub_site).xpos.copy() for e in c.elements},
        cabinet_sites={e.name: data.site(e.cabinet_site).xpos.copy() for e in c.elements},
        anchors=anchors,
        cabinet_pos=data.xpos[cab].copy(),
        cabinet_mat=data.xmat[cab].reshape(3, 3).copy(),
        tub_pos=data.xpos[tub].copy(),
        tub_quat=data.xquat[tub].copy(),
    )


def inside(model: mujoco.MjModel, body: int, root: int) -> bool:
    """Whether body lies in root's subtree."""
    while body > 0:
        if body == root:
            return True
        body = int(model.body_parentid[body])
    return False


def rotate(quat: np.ndarray, v: np.ndarray) -> np.ndarray:
    """v turned by quat (MuJoCo's arithmetic)."""
    out = np.empty(3)
    mujoco.mju_rotVecQuat(out, np.asarray(v, float), np.asarray(quat, float))
    return out


def unbalance_in_drum(model: mujoco.MjModel, data: mujoco.MjData, c: Contract) -> np.ndarray:
    """The unbalance's centre of mass in the drum body's frame (its hinge runs along y), from the
    body tree's local poses (exact for an unbalance body placed directly on the drum)."""
    drum = model.jnt_bodyid[model.joint(c.drum_joint).id]
    b = model.body(c.unbalance).id
    point = model.body_ipos[b].copy()
    if np.any(point):
        point = rotate(model.body_quat[b], point)
    point = model.body_pos[b] + point
    while model.body_parentid[b] != drum:
        b = int(model.body_parentid[b])
        if b == 0:  # not below the drum (the contract checks it turns with it): world frame
            return data.xmat[drum].reshape(3, 3).T @ (data.xipos[model.body(c.unbalance).id]
                                                      - data.xpos[drum])
        point = model.body_pos[b] + rotate(model.body_quat[b], point)
    return point
