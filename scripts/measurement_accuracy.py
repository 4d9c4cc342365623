"""Accuracy of the measurement chain on synthetic records with known truth.

    python scripts/measurement_accuracy.py [--out recordings/measurement_accuracy] [--full]
    python scripts/measurement_accuracy.py --checks [--seeds 3]
    python scripts/measurement_accuracy.py [--checks] --quick    # a few records (seconds, for the tests)

Synthesises records of the twin (twin.measurement.sensor.synthesize: 300 Hz, +-10 g, gravity on az) for
4 designs x 3 machines x 3 profiles (two run-up/hold/stop, one run-up cut at speed) x 4 sensor grades, estimates each with the
paper's chain (twin.measurement.estimate, automatic steady window) and compares with the truth
over the same windows. Prints markdown tables (worst case per sensor grade; --full: every record),
writes OUT.json (every record) and OUT.png (estimated vs true rpm(t) and displacement, like the
paper's Figs. 10-13).

Targets (what the chain must meet to be useful): steady displacement amplitude within 5 %, steady spin speed within 2 %, spin
speed tracked through the ramps above 3 Hz. "Tracked" is measured here as: the estimate is valid
on at least 98 % of the samples whose true speed is above 3 Hz (outside the first and last 0.5 s,
the Hilbert edge zone, invalid by construction), and within 2 % of the truth on 95 % of them (the
worst single sample is reported too).

--checks measures the record checks (twin.measurement.damage.inspect_samples) instead: how often they
refuse clean records (washer2d: 5 profiles, 900 and 1500 rpm among them, x 3 machines x 4 designs;
washer2d_sidemotor, whose friction dampers step the acceleration: 5 profiles, 1200 rpm among them,
x 4 machines x 10 designs, damper friction 10 to 80 N; each x 10 sensor grades x seeds), what they
catch on damaged ones (clipped at several ranges, one spike of several heights, a unit mistake)
with the error each damage leaves when it passes, and on both models the smallest glitch and
3-sample burst refused and what the largest glitch let pass does to the steady amplitude.
"""

from __future__ import annotations

import argparse
import dataclasses
import itertools
import math
import sys
from pathlib import Path

import numpy as np
from tqdm import tqdm

from twin import Machine, SpinProfile, load_model
from twin.core.design import PRESETS
from twin.core.errors import InputError
from twin.measurement.damage import MIN_DAMAGE_M_S2, SPIKE_K, SPIKE_WINDOW_S, axis_spikes, inspect_samples, pulse_allowance, spike_floor  # noqa: E402
from twin.measurement.estimate import estimate  # noqa: E402
from twin.measurement.record import STANDARD_G, UNITS, Record  # noqa: E402
from twin.measurement.sensor import SensorModel, record_step, synthesize  # noqa: E402
from twin.model.twin_model import models_dir
from twin.sim.simulation import SimOptions, simulate
from twin.core.output import write_json
from twin.measurement.signals import TABLE2_KEYS, acceleration_to_displacement, spike_ratio, table2_measures

DESIGNS = ("paper", "paper-f1", "paper-f2", "paper-f3")
HEAVY = dict(group_mass_kg=55.0, unbalance_mass_kg=1.2, unbalance_radius_m=0.22, unbalance_angle_rad=1.0)
LIGHT = dict(group_mass_kg=30.0, unbalance_mass_kg=0.4, unbalance_radius_m=0.25, unbalance_angle_rad=2.0)
MACHINES = {"default": Machine(), "heavy": Machine(**HEAVY), "light": Machine(**LIGHT)}
# The paper's experiment: run up to 900 rpm (eq. 3, tau 1.8 s), hold, switch off and coast down.
PROFILES = {
    "900rpm": SpinProfile(kind="updown", rpm=900.0, tau_s=1.8, duration_s=20.0, down_at_s=12.0),
    "600rpm": SpinProfile(kind="updown", rpm=600.0, tau_s=2.5, duration_s=20.0, down_at_s=12.0, tau_down_s=2.0),
    # eq. 3 alone: the record stops with the drum at 900 rpm (its last 3 s of displacement unreliable).
    "900rpm-cut": SpinProfile(kind="ramp", rpm=900.0, tau_s=1.8, duration_s=14.0),
}
BIAS = (0.4, -0.3, 0.5)  # m/s^2, a capacitive sensor's zero-g offsets (removed by the high-pass)
SENSORS = {
    "ideal": dict(noise_m_s2=0.0, bits=0, bias_m_s2=(0.0, 0.0, 0.0)),
    "good (0.02 m/s2, 16 bit)": dict(noise_m_s2=0.02, bits=16, bias_m_s2=BIAS),
    "MEMS (0.05 m/s2, 12 bit)": dict(noise_m_s2=0.05, bits=12, bias_m_s2=BIAS),
    "noisy (0.2 m/s2, 12 bit)": dict(noise_m_s2=0.2, bits=12, bias_m_s2=BIAS),
}
TRACK_HZ = 3.0
FIGURE_CASE = ("paper", "default", "900rpm", "MEMS (0.05 m/s2, 12 bit)")


def true_steady_window(t, rpm, tol=0.03):
    near = rpm >= (1 - tol) * rpm.max()
    idx = np.flatnonzero(near)
    return float(t[idx[0]]), float(t[idx[-1]])


def assess(syn, est) -> dict:
    t = syn.record.t
    truth = table2_measures(t, syn.x_m, syn.z_m, est.transient_s, est.steady_s)
    st = (t >= est.steady_s[0] - 1e-9) & (t <= est.steady_s[1] + 1e-9)
    rpm_true_steady = float(np.mean(syn.rpm[st]))
    f_true = syn.rpm / 60.0
    edge = est.freq_chain.edge_s  # the Hilbert edge zone, invalid by construction
    above = (f_true > TRACK_HZ) & (t >= t[0] + edge) & (t <= t[-1] - edge)
    rel = np.abs(est.rpm[above] - syn.rpm[above]) / syn.rpm[above]
    good = rel[np.isfinite(rel)]
    return {
        "steady_window_s": list(est.steady_s), "true_3pct_window_s": true_steady_window(t, syn.rpm),
        "x_ss_err_pct": 100 * (est.metrics["x_ss_amp_mm"] / truth["x_ss_amp_mm"] - 1),
        "z_ss_err_pct": 100 * (est.metrics["z_ss_amp_mm"] / truth["z_ss_amp_mm"] - 1),
        "rpm_steady_err_pct": 100 * (est.spin["rpm_steady"] / rpm_true_steady - 1),
        "coverage_above_3hz": float(np.isfinite(rel).mean()),
        "p95_err_above_3hz_pct": 100 * float(np.percentile(good, 95)),
        "max_err_above_3hz_pct": 100 * float(np.max(good)),
        "max_err_above_6hz_pct": 100 * float(np.nanmax(np.abs(est.rpm[f_true > 6] - syn.rpm[f_true > 6])
                                                       / syn.rpm[f_true > 6])),
        "tr_abs_err_mm": max(abs(est.metrics[k] - truth[k]) for k in TABLE2_KEYS[:4]),
        "chain_gain": est.chain_gain, "clipped": syn.clipped,
        "estimate": est.metrics, "truth": truth,
        "rpm_steady_est": est.spin["rpm_steady"], "rpm_steady_true": rpm_true_steady,
    }


def noise_floor() -> dict[str, tuple[float, float]]:
    """RMS and the largest |value| in a 5 s stretch of the chain's output for the noise alone."""
    out = {}
    for s, kw in SENSORS.items():
        if kw["noise_m_s2"] > 0:
            n = kw["noise_m_s2"] * np.random.default_rng(0).standard_normal(6001)
            x = acceleration_to_displacement(n, 300.0)[600:-600]
            out[s] = (1e3 * float(x.std()), 1e3 * float(np.abs(x[1300:2800]).max()))
    return out


def passes(r: dict) -> bool:
    return (abs(r["x_ss_err_pct"]) <= 5 and abs(r["z_ss_err_pct"]) <= 5 and abs(r["rpm_steady_err_pct"]) <= 2
            and r["coverage_above_3hz"] >= 0.98 and r["p95_err_above_3hz_pct"] <= 2)


def figure(path: Path, syn, est, title: str) -> None:
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    t = syn.record.t
    fig, ax = plt.subplots(3, 2, figsize=(13, 9), gridspec_kw={"width_ratios": [3, 1.2]})
    zooms = [(0.0, 2.5), (10.0, 10.4), (10.0, 10.4)]
    for c in range(2):
        a = ax[0, c]
        a.plot(t, syn.rpm, "k-", lw=1.2, label="true (drum speed)")
        a.plot(t, est.rpm, "r--", lw=1.2, label="estimated (Hilbert)")
        inv = ~est.valid
        a.fill_between(t, 0, 1, where=inv, transform=a.get_xaxis_transform(), color="0.85", lw=0,
                       label="invalid (< 1.5 Hz, weak, or record edge)")
        a.axhline(60 * 3.0, color="0.5", lw=0.6, ls=":")
        a.set_ylabel("spin speed (rpm)")
        for r in (1, 2):
            key, y = ("x", syn.x_m) if r == 1 else ("z", syn.z_m)
            e = est.x_m if r == 1 else est.z_m
            b = ax[r, c]
            b.plot(t, 1e3 * y, "k-", lw=1.0, label=f"true {key}")
            b.plot(t, 1e3 * e, "r--", lw=1.0, label=f"estimated {key}")
            b.set_ylabel(f"{key} (mm)")
        if c == 1:
            for r, (lo, hi) in enumerate(zooms):
                ax[r, c].set_xlim(lo, hi)
            ax[0, 1].set_ylim(0, 600)
    for r in range(3):
        for c in range(2):
            ax[r, c].grid(True, lw=0.3)
        ax[r, 0].axvspan(*est.steady_s, color="tab:green", alpha=0.08, lw=0)
    ax[0, 0].legend(loc="upper right", fontsize=8)
    ax[1, 0].legend(loc="upper right", fontsize=8)
    ax[2, 0].set_xlabel("t (s)")
    ax[2, 1].set_xlabel("t (s)")
    ax[0, 1].set_title("run-up (zoom)", fontsize=9)
    ax[1, 1].set_title("steady state (zoom)", fontsize=9)
    ax[0, 0].set_title(title + "; green: automatic steady window", fontsize=10)
    fig.tight_layout()
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, dpi=110)
    plt.close(fig)


CHECK_PROFILES = {**PROFILES,
                  "1500rpm": SpinProfile(kind="updown", rpm=1500.0, tau_s=2.0, duration_s=20.0, down_at_s=12.0),
                  "120rpm": SpinProfile(kind="updown", rpm=120.0, tau_s=1.0, duration_s=20.0, down_at_s=12.0)}
CHECK_SENSORS = [(0.0, 0), (0.002, 16), (0.005, 16), (0.02, 16), (0.02, 12), (0.05, 12), (0.05, 10), (0.1, 12),
                 (0.2, 12), (0.5, 12)]  # (noise RMS m/s^2, bits)
# The friction-damped model: its own design at four damper frictions and three other corners of its space at the
# friction bounds; the rig machine (models/rig.json), its own, heavy and light; the check profiles but 1500 rpm (beyond
# its validated 0.5 ms step: the step check refuses it), and 1200 rpm.
SM_MODEL = "washer2d_sidemotor"
SM_SHAPES = {"own": {}, "stiff": dict(k_r=8000.0, k_l=11000.0, zd=0.23, cw=10.0, x_l=0.14),
             "soft": dict(k_r=5000.0, k_l=7000.0, zd=0.14, cw=1.0, x_l=0.05),
             "mixed": dict(k_r=7000.0, k_l=8000.0, zd=0.17, cw=3.0, x_l=0.12)}
SM_FRICTIONS_N = {"own": (10.0, 20.0, 45.0, 80.0), "stiff": (10.0, 80.0), "soft": (10.0, 80.0), "mixed": (10.0, 80.0)}
SM_PROFILES = {**{p: CHECK_PROFILES[p] for p in ("900rpm", "600rpm", "900rpm-cut", "120rpm")},
               "1200rpm": SpinProfile(kind="updown", rpm=1200.0, tau_s=2.0, duration_s=20.0, down_at_s=12.0)}
DETECT_GRADES = [(0.0, 0), (0.02, 16), (0.05, 12), (0.2, 12)]
GLITCH_AT_S = 9.5  # in the steady hold of the 900 rpm profile


def _sensor(noise, bits, seed, range_g=10.0) -> SensorModel:
    return SensorModel(range_g=range_g, noise_m_s2=noise, bits=bits, seed=seed, bias_m_s2=BIAS if noise else (0, 0, 0))


def _verdict(t, acc, range_g=None) -> str:
    try:
        inspect_samples(t, acc, range_g=range_g)
        return "passed"
    except InputError as e:
        text = str(e)
        return next(k for k in ("clipped", "spike", "looks like", "outliers", "beyond") if k in text)


def _ss_err(t, acc, truth) -> str:
    """The steady x and z amplitude errors (%) of the record estimated without its checks."""
    est = estimate(Record(t=t, acc=acc, fs_hz=300.0, checks={}), transient=(0.0, 5.0), steady=(8.0, 11.5))
    tru = table2_measures(t, truth.x, truth.z, est.transient_s, est.steady_s)
    return ", ".join(f"{100 * (est.metrics[k] / tru[k] - 1):+.1f}" for k in ("x_ss_amp_mm", "z_ss_amp_mm"))


def _records(twin, designs: dict, machines: dict, profile: SpinProfile):
    """(design, machine, t, acc, gravity in acc, x, z) of every pair through the profile at 300 Hz (as synthesize)."""
    options, n = record_step(twin, SimOptions(), 300.0)
    gravity = bool(np.any(twin.gravity_vector(options.gravity)))
    pairs = list(itertools.product(designs, machines))
    runs = simulate(twin, [designs[d] for d, _ in pairs], [machines[m] for _, m in pairs], profile, options)
    for (d, m), tr in zip(pairs, runs):
        if not tr.ok:
            raise SystemExit(f"{twin.name} {d}/{m}: {tr.status} ({tr.message})")
        yield d, m, tr.t[::n], tr.acc[::n], gravity, tr.x[::n], tr.z[::n]


def _largest_departure(sp) -> float:
    """The largest |departure| among the spikes and bursts find_spikes flagged on an axis (0: none)."""
    return float(max([*sp.departure, *sp.burst_peaks], default=0.0))


def clean_study(twin, designs: dict, machines: dict, profiles: dict, seeds: int, grades=CHECK_SENSORS) -> None:
    """How often the record checks refuse clean records, and how near the others came to it."""
    stats = {g: {"records": 0, "refused": [], "flagged": 0, "noise": 0.0, "pulse": (0.0, ""), "over_step": 0.0,
                 "allowed": []} for g in grades}
    for p in tqdm(profiles, file=sys.stderr, desc=f"clean {twin.name}"):
        for d, m, t, a, gravity, *_ in _records(twin, designs, machines, profiles[p]):
            for (noise, bits), seed in itertools.product(grades, range(seeds)):
                acc = _sensor(noise, bits, seed, 20.0 if p == "1500rpm" else 10.0).read(a, gravity_in_acc=gravity)[0]
                s = stats[noise, bits]
                s["records"] += 1
                v = _verdict(t, acc)
                if v != "passed":
                    s["refused"].append(f"{d}/{m}/{p}/seed {seed}: {v}")
                spikes = [axis_spikes(t, acc[:, j]) for j in range(3)]
                s["allowed"].append(pulse_allowance(spikes[2]))
                for j, sp in enumerate(spikes):
                    dep, allowed, step = _largest_departure(sp), pulse_allowance(sp), max(sp.step_heights, default=0.0)
                    s["pulse"] = max(s["pulse"], (dep / allowed, f"{d}/{m}/{p}/seed {seed}, {'xyz'[j]}: {dep:.3g} m/s2 "
                                                                f"against {allowed:.3g} (largest step {step:.3g})"))
                    if step and dep > MIN_DAMAGE_M_S2:  # what the floor alone does not let pass
                        s["over_step"] = max(s["over_step"], dep / step)
                s["flagged"] += any(_largest_departure(sp) > 0 for sp in spikes)
                s["noise"] = max(s["noise"], max(float(spike_ratio(t, acc[:, j], SPIKE_K, SPIKE_WINDOW_S,
                                                                   spike_floor(acc[:, j]))[0].max()) for j in range(3)))
    total = sum(s["records"] for s in stats.values())
    print(f"Clean records of {twin.name}: {total} ({len(designs)} designs x {len(machines)} machines x {len(profiles)} "
          f"profiles x {len(grades)} sensor grades x {seeds} seeds), "
          f"refused: {sum(len(s['refused']) for s in stats.values())}\n")
    print("| noise (m/s2 RMS), bits | records | refused | with a spike or burst flagged (refused without the pulse "
          "allowance) | largest departure / spike threshold | largest flagged spike or burst / pulse allowance "
          f"| ... / its axis's largest step (those above {MIN_DAMAGE_M_S2:g} m/s2) | pulse allowance on az (m/s2) |")
    print("|---|---|---|---|---|---|---|---|")
    for g, s in stats.items():
        print(f"| {g[0]:g}, {g[1] or 'none'} | {s['records']} | {len(s['refused'])} | {s['flagged']} "
              f"| {s['noise']:.2f} | {s['pulse'][0]:.2f} | {s['over_step']:.2f} "
              f"| {min(s['allowed']):.3g}-{max(s['allowed']):.3g} |")
    for g, s in stats.items():
        if s["pulse"][0] > 0:
            print(f"tallest flagged at {g[0]:g}/{g[1]}: {s['pulse'][1]}")
        if s["refused"]:
            print(f"refused at {g}: " + "; ".join(s["refused"]))
    print()


def damaged_study(twin, quick: bool = False) -> None:
    """What the checks catch on the paper design's damaged records, and the error had they passed
    (quick: one clipping range and one spike height)."""
    _, _, t, a, _, x, z = next(_records(twin, {"paper": PRESETS["paper"]}, {"default": MACHINES["default"]},
                                        PROFILES["900rpm"]))
    truth = argparse.Namespace(x=x, z=z)
    grades = DETECT_GRADES
    print(f"Damaged records (paper design, default machine, 900 rpm; largest reading "
          f"{np.abs(a + [0, 0, 9.80665]).max() / STANDARD_G:.2f} g): verdict per sensor grade "
          f"{', '.join(f'{g[0]:g}/{g[1]}' for g in grades)}; steady x, z amplitude error (%) had it passed\n")
    print("| damage | verdicts | --range | error if passed (x, z %) |")
    print("|---|---|---|---|")
    for rg in (5.0,) if quick else (2.0, 4.0, 4.6, 5.0, 5.05, 5.5):
        accs = [dataclasses.replace(_sensor(nz, b, 1), range_g=rg).read(a)[0] for nz, b in grades]
        print(f"| clipped at +-{rg:g} g | {', '.join(_verdict(t, x) for x in accs)} "
              f"| {', '.join(_verdict(t, x, rg) for x in accs)} | {_ss_err(t, accs[2], truth)} |")
    i = int(round(GLITCH_AT_S * 300))
    for h in (1.0,) if quick else (0.3, 0.5, 1.0, 2.0, 5.0, 10 * STANDARD_G - 20):
        accs = []
        for nz, b in grades:
            x = _sensor(nz, b, 1).read(a)[0]
            x[i, 0] += h
            accs.append(x)
        print(f"| one spike of {h:.3g} m/s^2 on ax at {GLITCH_AT_S:g} s | {', '.join(_verdict(t, x) for x in accs)} "
              f"| | {_ss_err(t, accs[2], truth)} |")
    for file_scale, units, what in ((1 / STANDARD_G, "m/s2", "a record in g read as m/s2"),
                                    (1.0, "g", "a record in m/s2 read as g")):
        vs = []
        for nz, b in grades:  # the file's numbers, then read in the wrong units
            x = SensorModel(noise_m_s2=nz, bits=b, seed=1).read(a)[0] * file_scale * UNITS[units]
            try:
                inspect_samples(t, x, units=units)
                vs.append("passed")
            except InputError:
                vs.append("refused")
        print(f"| {what} | {', '.join(vs)} | | |")
    print()


def _smallest_caught(t, acc, i: int, axis: int, width: int) -> tuple[float, float]:
    """(largest passing, smallest refused) h in m/s^2, within 1 %: width samples from i raised by h on the axis."""
    def caught(h):
        x = acc.copy()
        x[i:i + width, axis] += h
        return _verdict(t, x) != "passed"
    lo, hi = 0.1, 300.0
    if caught(lo) or not caught(hi):
        return (0.0, lo) if caught(lo) else (hi, math.inf)
    while hi / lo > 1.01:
        mid = math.sqrt(lo * hi)
        lo, hi = (lo, mid) if caught(mid) else (mid, hi)
    return lo, hi


def _glitch_effect(t, acc, axis: int, h: float) -> tuple[float, float]:
    """What one sample raised by h on ax (axis 0) or az (2) does to the steady amplitude on its own axis (x, z):
    the worst change (%) over 20 positions from GLITCH_AT_S (a spin period at 900 rpm), and the bound
    100 h G / amplitude, G the chain's largest displacement for a unit one-sample glitch (no change exceeds it)."""
    key = "x_ss_amp_mm" if axis == 0 else "z_ss_amp_mm"

    def amp(x):
        return estimate(Record(t=t, acc=x, fs_hz=300.0, checks={}), transient=(0.0, 5.0),
                        steady=(8.0, 11.5)).metrics[key]
    clean = amp(acc)
    worst = 0.0
    for k in range(20):
        x = acc.copy()
        x[int(round(GLITCH_AT_S * 300)) + k, axis] += h
        worst = max(worst, amp(x) / clean - 1, key=abs)
    unit = np.zeros(t.size)
    unit[t.size // 2] = 1.0
    g_mm = 1e3 * float(np.max(np.abs(acceleration_to_displacement(unit, 300.0))))
    return 100 * worst, 100 * h * g_mm / clean


def detection_study(cases: dict) -> None:
    """The smallest glitch and 3-sample burst the checks catch at GLITCH_AT_S on ax and az, and what the
    largest glitch they let pass does to the steady amplitude."""
    print(f"What is caught (900 rpm up-hold-down, damage at {GLITCH_AT_S:g} s in the steady hold; sizes to 1 %): the "
          "pulse allowance of the clean record on ax and az (1.25 x the axis's largest step, at least 1 m/s^2), the "
          "smallest glitch (one sample raised) and 3-sample burst (three raised) refused on them, and what the "
          "largest glitch let pass does to the steady amplitude on its axis (x for ax, z for az): the worst change "
          "over 20 positions in a spin period, and the bound no position exceeds (its largest displacement through "
          "the chain over the amplitude)\n")
    print("| record | sensor | allowance ax, az (m/s2) | smallest caught glitch ax, az (m/s2) | smallest caught burst "
          "ax, az | one sample at +10 g on ax, az; three raised by 5, 6, 4.5 g on ax, az "
          "| largest passing glitch: steady x, z change (bound) (%) |")
    print("|---|---|---|---|---|---|---|")
    i = int(round(GLITCH_AT_S * 300))
    for label, (twin, design, machine) in tqdm(cases.items(), file=sys.stderr, desc="detection"):
        t, a, gravity = next(_records(twin, {"d": design}, {"m": machine}, PROFILES["900rpm"]))[2:5]
        for nz, b in DETECT_GRADES:
            acc = _sensor(nz, b, 1).read(a, gravity_in_acc=gravity)[0]
            allowed = [pulse_allowance(axis_spikes(t, acc[:, j])) for j in (0, 2)]
            glitch = [_smallest_caught(t, acc, i, j, 1) for j in (0, 2)]
            burst = [_smallest_caught(t, acc, i, j, 3)[1] for j in (0, 2)]
            damaged = []
            for j, rows in ((0, 1), (2, 1), (0, 3), (2, 3)):
                x = acc.copy()
                if rows == 1:
                    x[i, j] = 10 * STANDARD_G  # a full-scale glitch
                else:
                    x[i:i + 3, j] += np.array([5.0, 6.0, 4.5]) * STANDARD_G
                damaged.append(_verdict(t, x))
            effect = [_glitch_effect(t, acc, j, g[0]) for j, g in zip((0, 2), glitch)]
            print(f"| {label} | {nz:g}/{b} | {allowed[0]:.3g}, {allowed[1]:.3g} "
                  f"| {glitch[0][1]:.3g}, {glitch[1][1]:.3g} | {burst[0]:.3g}, {burst[1]:.3g} | {', '.join(damaged)} | "
                  + ", ".join(f"{e[0]:+.1f} (<= {e[1]:.1f})" for e in effect) + " |")
    print()


def checks_study(twin, seeds: int, quick: bool = False) -> None:
    """quick: one washer2d record at two sensor grades, one seed, and no detection study (its searches
    take a minute)."""
    sm = load_model(SM_MODEL)
    rig = Machine.load(models_dir() / "rig.json", base=sm.machine)  # the paper's rig machine, on this geometry
    designs, machines, profiles = {d: PRESETS[d] for d in DESIGNS}, MACHINES, CHECK_PROFILES
    sm_designs = {f"{s}/fric {f:g}": sm.design.replace(fric=f, **SM_SHAPES[s])
                  for s in SM_SHAPES for f in SM_FRICTIONS_N[s]}
    sm_machines = {"rig": rig, "model": sm.machine, "heavy": sm.machine.replace(**HEAVY),
                   "light": sm.machine.replace(**LIGHT)}
    sm_profiles, frictions, grades = SM_PROFILES, (10.0, 45.0, 80.0), CHECK_SENSORS
    if quick:
        designs, machines, profiles = {"paper": PRESETS["paper"]}, {"default": MACHINES["default"]}, \
            {"900rpm": CHECK_PROFILES["900rpm"]}
        seeds, grades = 1, CHECK_SENSORS[::5]
    clean_study(twin, designs, machines, profiles, seeds, grades)
    if not quick:  # quick: washer2d alone (the side motor's 0.25 ms steps cost a second a record)
        clean_study(sm, sm_designs, sm_machines, sm_profiles, seeds, grades)
    damaged_study(twin, quick)
    if quick:
        return
    detection_study({"washer2d paper, default machine": (twin, PRESETS["paper"], MACHINES["default"]),
                     **{f"sidemotor fric {f:g} N, rig": (sm, sm.design.replace(fric=f), rig) for f in frictions}})


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--out", default="recordings/measurement_accuracy", help="output stem (.json, .png)")
    ap.add_argument("--full", action="store_true", help="also print every record")
    ap.add_argument("--checks", action="store_true", help="measure the record checks instead (see above)")
    ap.add_argument("--seeds", type=int, default=3, help="--checks: noise seeds per clean record (default 3)")
    ap.add_argument("--quick", action="store_true",
                    help="the figure's design, machine and profile with two sensor grades (with --checks: one "
                         "washer2d record, no detection study); seconds, for the tests")
    args = ap.parse_args(argv)
    twin = load_model()
    if args.checks:
        checks_study(twin, args.seeds, args.quick)
        return 0
    designs, machines, profiles, sensors = DESIGNS, MACHINES, PROFILES, SENSORS
    if args.quick:  # the figure's case, and the ideal sensor the design table reads
        d0, m0, p0, s0 = FIGURE_CASE
        designs, machines, profiles = (d0,), {m0: MACHINES[m0]}, {p0: PROFILES[p0]}
        sensors = {s: SENSORS[s] for s in SENSORS if s in (s0, "ideal")}
    cases = [(d, m, p, s) for d in designs for m in machines for p in profiles for s in sensors]
    rows, fig_data = [], None
    for seed, (d, m, p, s) in enumerate(tqdm(cases, desc="records", file=sys.stderr)):
        sensor = SensorModel(fs_hz=300.0, seed=seed, **SENSORS[s])
        syn = synthesize(twin, PRESETS[d], MACHINES[m], PROFILES[p], sensor)
        if not syn.ok:
            raise SystemExit(f"{d}/{m}/{p}: simulation diverged ({syn.trajectory.message})")
        est = estimate(syn.record)
        r = {"design": d, "machine": m, "profile": p, "sensor": s, "seed": seed, **assess(syn, est)}
        r["pass"] = passes(r)
        rows.append(r)
        if (d, m, p, s) == FIGURE_CASE:
            fig_data = (syn, est)
        if m == "default" and p == "900rpm" and s == "ideal":
            ez = estimate(syn.record, speed_axis="z")
            r["speed_from_az"] = {k: assess(syn, ez)[k] for k in ("p95_err_above_3hz_pct", "max_err_above_3hz_pct")}
            st = (syn.record.t >= est.steady_s[0]) & (syn.record.t <= est.steady_s[1])
            r["true_mean_in_steady_mm"] = [1e3 * float(np.mean(syn.x_m[st])), 1e3 * float(np.mean(syn.z_m[st]))]
    out = Path(args.out)
    out.parent.mkdir(parents=True, exist_ok=True)
    write_json(out.with_suffix(".json"), {"cases": rows, "track_hz": TRACK_HZ})
    figure(out.with_suffix(".png"), *fig_data, title=" / ".join(FIGURE_CASE))

    print(f"Synthetic records: {len(designs)} designs x {len(machines)} machines x {len(profiles)} profiles "
          f"per sensor grade; 300 Hz, +-10 g, gravity on az, bias {BIAS} m/s^2 except 'ideal'.")
    print("Worst case over each sensor grade (errors of the estimate against the truth, same windows):\n")
    print("| sensor | records | steady amp. x err (%) | steady amp. z err (%) | steady speed err (%) "
          "| valid above 3 Hz (min) | speed err above 3 Hz, p95 (%) | max (%) | max above 6 Hz (%) "
          "| transient abs. err (mm) | pass |")
    print("|---|---|---|---|---|---|---|---|---|---|---|")
    for s in sensors:
        g = [r for r in rows if r["sensor"] == s]

        def worst(key, g=g):
            return max((r[key] for r in g), key=abs)
        print(f"| {s} | {len(g)} | {worst('x_ss_err_pct'):+.2f} | {worst('z_ss_err_pct'):+.2f} "
              f"| {worst('rpm_steady_err_pct'):+.3f} | {100 * min(r['coverage_above_3hz'] for r in g):.1f} % "
              f"| {max(r['p95_err_above_3hz_pct'] for r in g):.2f} | {max(r['max_err_above_3hz_pct'] for r in g):.1f} "
              f"| {max(r['max_err_above_6hz_pct'] for r in g):.1f} | {max(r['tr_abs_err_mm'] for r in g):.2f} "
              f"| {sum(r['pass'] for r in g)}/{len(g)} |")
    gains = {p: [r["chain_gain"] for r in rows if r["sensor"] == "ideal" and r["profile"] == p] for p in profiles}
    print("\nChain gain at the steady speed (filters and trapezoidal rule; 1 = exact): "
          + ", ".join(f"{p} {min(g):.4f}-{max(g):.4f}" for p, g in gains.items()))
    print("Displacement noise floor of the chain (white noise alone through it, 20 s at 300 Hz): "
          + ", ".join(f"{s.split(' (')[0]} {v[0]:.3f} mm RMS / {v[1]:.3f} mm peak in 5 s"
                      for s, v in noise_floor().items()))
    w = [abs(r["steady_window_s"][0] - r["true_3pct_window_s"][0]) for r in rows]
    print(f"Automatic steady window start vs the true 3 % window: worst {max(w):.3f} s off.")
    print("\nBy design (ideal sensor, 900 rpm, default machine): transient extremes, estimate / truth (mm); the "
          "true mean displacement over the steady window (mm; the chain's high-pass cannot see it); the speed "
          "error above 3 Hz (p95 / max, %) read from ax (default) and from az:\n")
    print("| design | " + " | ".join(TABLE2_KEYS[:4]) + " | true mean x, z in steady (mm) | speed from ax | from az |")
    print("|---|" + "---|" * 7)
    for d in designs:
        r = next(r for r in rows if (r["design"], r["machine"], r["profile"], r["sensor"]) ==
                 (d, "default", "900rpm", "ideal"))
        az = r["speed_from_az"]
        print(f"| {d} | " + " | ".join(f"{r['estimate'][k]:.2f} / {r['truth'][k]:.2f}" for k in TABLE2_KEYS[:4])
              + f" | {r['true_mean_in_steady_mm'][0]:+.2f}, {r['true_mean_in_steady_mm'][1]:+.2f} "
              f"| {r['p95_err_above_3hz_pct']:.2f} / {r['max_err_above_3hz_pct']:.1f} "
              f"| {az['p95_err_above_3hz_pct']:.2f} / {az['max_err_above_3hz_pct']:.1f} |")
    if args.full:
        print("\n| design | machine | profile | sensor | x amp err % | z amp err % | speed err % | valid >3 Hz "
              "| p95 % | max % | tr err mm | pass |")
        print("|---|---|---|---|---|---|---|---|---|---|---|---|")
        for r in rows:
            print(f"| {r['design']} | {r['machine']} | {r['profile']} | {r['sensor']} | {r['x_ss_err_pct']:+.2f} "
                  f"| {r['z_ss_err_pct']:+.2f} | {r['rpm_steady_err_pct']:+.3f} | {100 * r['coverage_above_3hz']:.1f} "
                  f"| {r['p95_err_above_3hz_pct']:.2f} | {r['max_err_above_3hz_pct']:.1f} | {r['tr_abs_err_mm']:.2f} "
                  f"| {'yes' if r['pass'] else 'NO'} |")
    print(f"\nWrote {out.with_suffix('.json')} and {out.with_suffix('.png')}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
