"""The stepping criteria in 3D: what friction and the feet must resist of the forces on the cabinet.

The paper's criterion (twin.core.metrics.stepping_margin) holds the horizontal force of the group
on the cabinet against the friction its weight gives. Here the same question in 3D, for a cabinet
held still on its feet (the state whose consistency the criterion tests, so the cabinet's own
inertia plays no part), from the wrench the group puts on it (force F and moment M about the
footprint centre P, on the floor) and the cabinet's own weight:

- normal forces: the feet's normal forces N_i balance the vertical load and its tipping moments
  about x and y. Four feet are statically indeterminate; the distribution of a rigid cabinet on
  equally compliant feet (N linear in the feet's positions, the least-norm solution) is taken;
- translational_margin_N = fc sum N_i - |F_xy|: the paper's criterion, the horizontal force in 3D;
- rotational_margin_Nm = fc sum N_i^+ |r_i| - |M_z|: the largest friction moment the feet can
  resist turning about the footprint centre (each foot's friction at its lever arm r_i), less the
  yaw moment (N_i^+ = max(N_i, 0): a foot pulled up carries no friction);
- lift_margin_N = min_i N_i: a foot whose share would be negative lifts.

Each margin is the least over time; > 0 means the criterion holds. A cabinet can also slip in a
combination of sliding and turning at loads below both limits; the contact simulation is the
truth these are held against (docs/walking.md).
"""

from __future__ import annotations

import numpy as np

KEYS = ("translational_margin_N", "rotational_margin_Nm", "lift_margin_N")


def normal_forces(feet_xy: np.ndarray, load_force: np.ndarray, load_moment: np.ndarray) -> np.ndarray:
    """Each foot's normal force (N, (..., nfoot)) holding a cabinet still under a load (force and moment
    about the footprint centre on the floor, world axes, (..., 3); the load is everything on the cabinet
    but the feet: the group's wrench and the cabinet's weight).

    Balance: sum N = -F_z; the feet's moments about x and y cancel the load's (sum N y = -M_x,
    sum N x = M_y); among the solutions, a rigid cabinet on equal feet takes the least-norm one.
    """
    feet_xy = np.asarray(feet_xy, float)
    x, y = feet_xy[..., 0], feet_xy[..., 1]
    a = np.stack([np.ones_like(x), y, -x], axis=-2)  # (..., 3, nfoot): sum N, sum N y, -sum N x
    b = np.stack([-load_force[..., 2], -load_moment[..., 0], -load_moment[..., 1]], axis=-1)
    # least norm: N = A^T (A A^T)^-1 b (A A^T is 3 x 3 and regular for three feet or more not in a line)
    lam = np.linalg.solve(a @ np.swapaxes(a, -1, -2), b[..., None])
    return (np.swapaxes(a, -1, -2) @ lam)[..., 0]


def margins(feet_xy: np.ndarray, load_force: np.ndarray, load_moment: np.ndarray, friction: float) -> dict:
    """The three margins over time ((nstep,) each) and the feet's normal forces (nstep, nfoot), for loads
    (nstep, 3) about the footprint centre (see the module doc)."""
    n = normal_forces(feet_xy, load_force, load_moment)
    arms = np.linalg.norm(np.asarray(feet_xy, float), axis=-1)
    held = np.sum(np.maximum(n, 0.0) * arms, axis=-1)
    return {"translational_margin_N": friction * n.sum(axis=-1) - np.hypot(load_force[..., 0], load_force[..., 1]),
            "rotational_margin_Nm": friction * held - np.abs(load_moment[..., 2]),
            "lift_margin_N": n.min(axis=-1), "normal_N": n}


