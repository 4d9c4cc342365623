"""The independent reference (tests/reference_ode.py) agrees with itself in its two forms: a single
group's equations written out in scalars (System.rhs_one, what solve_ivp integrates for one group)
and the same equations on arrays (System.accelerations, what it integrates for groups together and
what gives every group's cabinet forces), and groups integrated together are the groups
integrated alone.

Tolerances: the two forms differ in the order of their sums only: 1e-12 relative, or 1e-12 of the
largest component where a component is nearly zero. Integrated together, solve_ivp's step control
holds the RMS of all the groups' errors rather than each one's, so a group's trajectory moves by
the reference's own error: measured at most 4.1e-10 of its largest value for frictionless groups
(DOP853 at rtol 1e-10; the same group alone at rtol 1e-11 moves by 4.1e-10) and 4.1e-8 with
friction (LSODA; alone at 1e-11: 2.2e-8); held to ten times that."""

import math

import numpy as np
import pytest
from planar_models import sidemotor_group
from reference_ode import Element, Group, Mass, Schedule, System, paper_group, reference

from twin import Design, Machine, SpinProfile, load_model

PAPER = Design(k=6155, c=308.6, xs=0.075, zs=0.19, xd=0.075, zd=0.205)
FLAT = Design(k=7500, c=150, xs=0.1301, zs=0.09, xd=0.03, zd=0.207)
HEAVY = Machine(group_mass_kg=55.0, unbalance_mass_kg=1.2, unbalance_radius_m=0.22, unbalance_angle_rad=1.0)


def rolling(friction: float) -> Group:
    """An asymmetric rolling group with parts off the axis, preloaded springs and friction dampers."""
    masses = (Mass(30.0, 0.0, 0.0, 1.1), Mass(6.0, 0.2, -0.15, 0.01), Mass(3.0, -0.18, 0.2, 0.005))
    els = (Element((0.1, 0.25), (0.08, 0.2), k=6000, rest=0.2), Element((-0.17, 0.24), (-0.05, 0.13), k=4500),
           Element((0.15, -0.25), (0.02, -0.2), c=60, friction=friction),
           Element((-0.14, -0.26), (-0.03, -0.19), c=90, friction=friction))
    return Group(masses, els, 0.9, 0.24, 0.7, drum_iyy=0.3, roll=True, gravity=True)


def pairs():
    """Two groups of one structure for each kind the reference integrates."""
    sm = load_model("washer2d_sidemotor")
    schedule = Schedule(20, 300, 0.015)
    return {
        "paper": [paper_group(PAPER, Machine()), paper_group(FLAT, HEAVY)],
        "controlled": [paper_group(PAPER, Machine(), schedule, 1500.0), paper_group(FLAT, HEAVY, schedule, 2500.0)],
        "rolling": [rolling(20.0), rolling(45.0)],
        "sidemotor": [sidemotor_group(sm.design, sm.machine),
                      sidemotor_group(sm.design.replace(k_l=sm.design["k_l"] * 1.2, fric=10.0), sm.machine)],
    }


@pytest.mark.parametrize("kind", ["paper", "controlled", "rolling", "sidemotor"])
def test_the_scalar_equations_are_the_array_equations(kind):
    groups = pairs()[kind]
    together = System(groups, SpinProfile(), v_eps=1e-3)
    rng = np.random.default_rng(1)
    for t in (0.0, 0.37, 2.9):
        together.u = float(t > 1.0)
        states = [np.concatenate([rng.normal(0, [0.01, 0.01, 0.02, 0.2, 0.2, 0.5, 40.0]),
                                  rng.random(together.ns)]) for _ in groups]
        both = together.rhs(t, np.concatenate(states)).reshape(len(groups), -1)
        for g, y, arrays in zip(groups, states, both):
            one = System(g, SpinProfile(), v_eps=1e-3)
            one.u = together.u
            scalars = np.array(one.rhs(t, y))
            assert scalars.shape == arrays.shape
            np.testing.assert_allclose(scalars, arrays, rtol=1e-12, atol=1e-12 * np.abs(arrays).max())
    assert not np.allclose(both[0], both[1])  # two different groups: a mix-up could not pass


@pytest.mark.parametrize("kind", ["paper", "controlled", "sidemotor"])
def test_groups_integrated_together_are_the_groups_integrated_alone(kind):
    profile = SpinProfile(rpm=600, tau_s=0.1, duration_s=0.3)
    t = np.arange(601) * 0.0005
    groups = pairs()[kind]
    rel = 5e-7 if kind == "sidemotor" else 5e-9  # friction: LSODA
    together = reference(groups, profile, t, states=True)
    for g, run in zip(groups, together):
        alone = reference(g, profile, t, states=True)
        for a, b in zip(run, alone):
            assert a.shape == b.shape
            np.testing.assert_allclose(a, b, rtol=0, atol=rel * np.abs(b).max(initial=0.0))
    assert np.abs(together[0][3] - together[1][3]).max() > 1.0  # N: the groups' forces differ


def test_the_rolling_group_rests_where_its_forces_and_torques_balance():
    g = rolling(0.0)
    sys_ = System(g, SpinProfile(rpm=0.0))
    q = sys_.rest_pose()
    y = np.concatenate([q, [0.0, 0.0, 0.0, -g.beta0 - math.pi / 2 - q[2]]])  # the unbalance below the axis
    acc = sys_.rhs(0.0, y)[3:6]
    assert abs(q[2]) > 1e-4  # it does roll under its off-axis parts
    np.testing.assert_allclose(acc, 0.0, atol=1e-9)
