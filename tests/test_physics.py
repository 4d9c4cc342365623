"""The MuJoCo twin against an independent solve_ivp reference of the paper's equations.

Tolerance 1 % (the issue's bar). scripts/convergence.py measures the default RK4 at 5 ms within
0.17 % of this reference on these designs and machines (floor 0.11 % from the spin servo's
compliance at kv = 100), so 1 % leaves a 6x margin and would still catch a wrong sign or force.

The ten references (five designs on two machines) are integrated together, once for both tests
(reference_metrics_batch: one solve_ivp, a tenth of the Python calls); integrated one at a time
instead, every metric moves by at most 4e-10 relative (measured on these ten: the reference's own
tolerance at rtol 1e-10), 2.5e7 times below the bar; tests/test_reference_ode.py holds groups
integrated together to the groups integrated alone.
"""

import math

import numpy as np
import pytest
from reference_ode import reference_metrics_batch

from twin import Design, Machine, SimOptions, SpinProfile, evaluate, simulate

KEYS = ("x_tr_max_mm", "x_tr_min_mm", "z_tr_max_mm", "z_tr_min_mm", "x_ss_amp_mm", "z_ss_amp_mm",
        "radial_max_mm", "f1", "f2", "f3")
DESIGNS = [
    Design(k=6155, c=308.6, xs=0.075, zs=0.19, xd=0.075, zd=0.205),     # the paper's original
    Design(k=5000, c=150, xs=0.03, zs=0.09, xd=0.03, zd=0.10),          # all genes low
    Design(k=7500, c=400, xs=0.1301, zs=0.2328, xd=0.1301, zd=0.207),   # all genes high
    Design(k=7500, c=150, xs=0.1301, zs=0.09, xd=0.03, zd=0.207),       # flat springs: strongly nonlinear
    Design(k=5357.1, c=221.4, xs=0.0586, zs=0.1517, xd=0.1158, zd=0.1306),
]
MACHINES = [Machine(), Machine(group_mass_kg=55.0, unbalance_mass_kg=1.2, unbalance_radius_m=0.22,
                               unbalance_angle_rad=1.0)]


@pytest.fixture(scope="module")
def references():
    """The reference metrics of every design on every machine: {machine index: [metrics per design]}."""
    pairs = [(i, d) for i in range(len(MACHINES)) for d in DESIGNS]
    got = reference_metrics_batch([d for _, d in pairs], [MACHINES[i] for i, _ in pairs], SpinProfile())
    return {i: [r for (j, _), r in zip(pairs, got) if j == i] for i in range(len(MACHINES))}


@pytest.mark.parametrize("machine", MACHINES, ids=["default-machine", "heavy-machine"])
def test_metrics_match_solve_ivp_reference(twin_model, machine, references):
    profile = SpinProfile()
    got = evaluate(twin_model, DESIGNS, machine, profile)
    for design, g, r in zip(DESIGNS, got, references[MACHINES.index(machine)]):
        assert g.status == "ok"
        for k in KEYS:
            assert getattr(g, k) == pytest.approx(getattr(r, k), rel=0.01), (design, k)
        # The margin crosses zero, so compare it in N against M g fc (137 N here).
        assert abs(g.stepping_margin_N - r.stepping_margin_N) < 0.01 * machine.machine_mass_kg * 9.81 * 0.2
        assert g.stepping_ok == r.stepping_ok


def test_newtonian_unbalance_not_the_printed_sign(twin_model):
    """The unbalance force (docs/paper.md): the Newtonian x transient peak is about 6.1 mm, the printed sign's
    10.0 mm."""
    m = evaluate(twin_model, [twin_model.design], twin_model.machine)[0]  # the model machine's numbers
    assert m.x_tr_max_mm == pytest.approx(6.1, abs=0.1)
    assert m.x_ss_amp_mm == pytest.approx(4.47, abs=0.03)


def test_steady_amplitude_tends_to_mu_r_over_m_at_high_speed(twin_model):
    machine = Machine()
    profile = SpinProfile(rpm=3000, tau_s=0.5, duration_s=8.0)
    opts = SimOptions(timestep_s=0.0005)
    traj = simulate(twin_model, twin_model.design, machine, profile, opts)[0]
    ss = traj.t > 7.0  # the spin-up's free vibration has decayed (zeta ~ 0.14 at 1 Hz)
    amp = (traj.x[ss].max() - traj.x[ss].min()) / 2
    ratio = machine.unbalance_mass_kg * machine.unbalance_radius_m / machine.group_mass_kg
    assert amp == pytest.approx(ratio, rel=0.01)
    assert (traj.z[ss].max() - traj.z[ss].min()) / 2 == pytest.approx(ratio, rel=0.01)


def test_batched_equals_one_at_a_time(twin_model):
    designs = DESIGNS[:3]
    together = simulate(twin_model, designs)
    for d, tr in zip(designs, together):
        alone = simulate(twin_model, d, options=SimOptions(nthread=1))[0]
        np.testing.assert_array_equal(tr.x, alone.x)
        np.testing.assert_array_equal(tr.force, alone.force)


def test_spin_follows_the_profile(twin_model):
    tr = simulate(twin_model)[0]
    assert np.max(np.abs(tr.spin - tr.spin_command)) < 0.1  # rad/s, of 94 rad/s
    assert tr.angle[0] == tr.machine.unbalance_angle_rad and np.all(np.diff(tr.angle) >= 0)


def test_gravity_with_preload_keeps_the_equilibrium(twin_model):
    """Gravity on: the preloaded springs hold the group where the paper's model has it.

    The dynamics differ a little on purpose: a preloaded spring adds transverse stiffness T0/l
    (about 1 kN/m here) that the paper's equations leave out; the 15 Hz steady state barely sees it.
    """
    hanging = Machine(unbalance_angle_rad=-math.pi / 2)  # at rest under gravity the unbalance hangs low
    still = simulate(twin_model, machines=hanging, profile=SpinProfile(rpm=0, duration_s=2.0),
                     options=SimOptions(gravity=True))[0]
    assert np.abs(still.x).max() < 1e-9 and np.abs(still.z).max() < 1e-9
    assert np.abs(still.force).max() < 1e-6  # dynamic cabinet force: the static weight is taken out
    on = evaluate(twin_model, [twin_model.design], hanging, options=SimOptions(gravity=True))[0]
    off = evaluate(twin_model, [twin_model.design], hanging, options=SimOptions(gravity=False))[0]
    assert on.x_ss_amp_mm == pytest.approx(off.x_ss_amp_mm, rel=0.01)
    assert on.z_ss_amp_mm == pytest.approx(off.z_ss_amp_mm, rel=0.01)


def test_diverged_run_is_flagged_not_returned_as_numbers(twin_model):
    stiff = twin_model.design.replace(k=1e9)
    tr = simulate(twin_model, stiff)[0]
    assert tr.status == "diverged" and tr.message
    m = evaluate(twin_model, [stiff])[0]
    assert m.status == "diverged" and math.isnan(m.x_ss_amp_mm) and not m.stepping_ok
    assert m.fitness("f3") == 0.0


def test_unbalance_angle_shifts_the_transient(twin_model):
    a = evaluate(twin_model, [twin_model.design], Machine(unbalance_angle_rad=0.0))[0]
    b = evaluate(twin_model, [twin_model.design], Machine(unbalance_angle_rad=math.pi / 2))[0]
    assert a.x_ss_amp_mm == pytest.approx(b.x_ss_amp_mm, rel=2e-3)
    assert abs(a.x_tr_max_mm - b.x_tr_max_mm) > 0.05
