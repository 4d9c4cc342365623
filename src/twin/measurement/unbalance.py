"""The unbalance and the load's inertia from a drive record (speed and torque; the tub accelerometer
too where the record has it), with the suspension's bias corrected on the twin.

Three steps. The record is checked and cut into its plateau and ramp (twin.measurement.torque_ripple):
a record without a constant-speed plateau, one whose plateau lies below the speed at which the
laundry sticks to the drum, or one whose torque ripples at another frequency than its speed says
the drum turns is refused by name. The fits give the raw estimate: the ripple's amplitude over g
(kg m) and the inertia from the ramp. The twin then corrects them: it runs the same measurement on
the named model and machine with the raw estimate as its unbalance (at the angle the fit found),
reads it through the same sensor without noise and fits it the same way; what the fit gets wrong
there (the suspension's share of the ripple, near its resonances) is the bias, taken out. The runs
look for the unbalance whose fit on the twin reads what the record's fit reads (a secant search,
CORRECTION_ITERATIONS runs in all).
"""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Sequence

import numpy as np

from twin.core.design import Design
from twin.core.errors import InputError
from twin.core.machine import Machine
from twin.core.profiles import SpinProfile
from twin.core.units import GRAVITY, RPM
from twin.measurement import torque_ripple as tr
from twin.measurement.drive import (MEASUREMENT_TAU_S, DriveRecord, DriveSensor, DrumInertia, drive_step, drum_inertia,
                                    measurement_profile, record_of)

CORRECTION_ITERATIONS = 3  # twin runs per estimate, each at the secant's next value (docs/unbalance.md)
RETRIES = 3  # a correction run the twin cannot complete is tried again at half the unbalance, this often
MIN_SIM_KG = 0.01  # the correction's run holds at least this unbalance (a machine's must be > 0)
MAX_GROUP_SHARE = 0.5  # an unbalance above half the group's mass is a torque in the wrong units
INERTIA_RANGE = (0.5, 5.0)  # the ramp's inertia within this of the model's drum with the estimate, or units wrong
OUT_OF_STEP_BAND = (0.2, 12.0)  # the torque's lines are searched from 0.2 to 12 drum frequencies


def sticking_rpm(radius_m: float, gravity_m_s2: float = GRAVITY) -> float:
    """The drum speed (rpm) above which laundry at radius_m is pressed to the drum: w^2 r = g."""
    return math.sqrt(gravity_m_s2 / radius_m) / RPM


@dataclasses.dataclass(frozen=True)
class Raw:
    """A record's fits before the twin's correction (see the module); kg m, rad, kg m^2."""

    record: DriveRecord
    spans: tr.Spans
    ripple: tr.RippleFit
    inertia: tr.InertiaFit | None
    gravity_m_s2: float
    unbalance_kg_m: float
    unbalance_kg_m_sigma: float
    angle_rad: float
    acc: tuple[float, float] | None  # the accelerometer's once-per-turn size (m/s^2) and its sigma
    ramp_rpm: float | None  # the speed the ramp levels off at
    tau_s: float  # the first-order lag the record's ramp (else its approach) follows
    ramp_start_s: float | None  # when the ramp starts (its setpoint switched)

    @property
    def plateau_rpm(self) -> float:
        return self.spans.plateau_rpm

    @property
    def inertia_window(self) -> tr.Window | None:
        if self.spans.ramp is None:
            return None
        p, r = self.spans.plateau, self.spans.ramp
        t = self.record.t
        return tr.Window((t >= p.start_s - 1e-9) & (t <= r.end_s + 1e-9), p.start_s, r.end_s)


def _lag(t: np.ndarray, speed: np.ndarray, start_rpm: float, t_guess: float, level_guess: float,
         tau_guess: float = 0.5) -> tuple[float, float, float] | None:
    """(tau, t0, level) of a first-order step from start_rpm: speed = start_rpm until t0, then
    level - (level - start_rpm) exp(-(t - t0) / tau), fitted by least squares; None if it fails."""
    from scipy.optimize import curve_fit

    def step(x, t0, tau, level):
        return start_rpm + (level - start_rpm) * -np.expm1(-np.maximum(x - t0, 0.0) / tau)

    try:
        (t0, tau, level), *_ = curve_fit(step, t, speed, p0=(t_guess, tau_guess, level_guess),
                                         bounds=([t[0], 0.02, start_rpm], [t[-1], 10.0, np.inf]))
    except (RuntimeError, ValueError):
        return None
    return float(tau), float(t0), float(level)


def raw_estimate(record: DriveRecord, radius_m: float, gravity_m_s2: float = GRAVITY,
                 where: str | None = None, inertia_kg_m2: float | None = None) -> Raw:
    """The record's fits (InputError, one line, for a record without a constant-speed plateau, with the
    drum below the sticking speed at radius_m, or with speed and torque out of step). The plateau's
    ripple is the load's, T - J w' (twin.measurement.torque_ripple.fit_ripple), J the ramp's inertia,
    else inertia_kg_m2 (a model's drum: a record without a ramp), else none taken out."""
    where = where or f"record {record.source!r}"
    t, s, q = record.t - record.t[0], np.asarray(record.speed_rpm, float), np.asarray(record.torque_Nm, float)
    fs = record.fs_hz
    spans = tr.find_spans(t, s, fs)
    need = (f"at least {tr.MIN_PLATEAU_S:g} s and {tr.MIN_TURNS:g} drum turns after its first {tr.SETTLE_S:g} s "
            f"(the speed changing by less than {tr.PLATEAU_SLOPE_RPM_S:g} rpm/s, above {tr.MIN_RPM:g} rpm)")
    top = float(np.max(s))
    units = (f"; the record's highest speed is {top:.3g} rpm: is speed_rpm in rpm?" if top < 3 * tr.MIN_RPM else "")
    if spans.plateau is None:
        if spans.run is None:
            raise InputError(f"{where} has no constant-speed plateau: the speed never stays constant above "
                             f"{tr.MIN_RPM:g} rpm{units}; the unbalance needs one of {need}")
        raise InputError(f"{where} has no constant-speed plateau long enough: the longest lasts {spans.longest_s:.3g} s "
                         f"({spans.longest_turns:.3g} turns at {spans.plateau_rpm:.4g} rpm){units}; the unbalance needs "
                         f"{need}")
    p = spans.plateau
    drum_hz = spans.plateau_rpm / 60.0
    psi = tr.drum_angle(t, s)
    f_hi = min(OUT_OF_STEP_BAND[1] * drum_hz, 0.45 * fs)
    line = tr.strongest_line(t, q, p, drum_hz, OUT_OF_STEP_BAND[0] * drum_hz, f_hi)
    if line.amplitude > max(line.drum_amplitude, line.threshold):
        ratio = line.freq_hz / drum_hz
        hint = next((h for r, h in ((60 / (2 * math.pi), ": is speed_rpm in rad/s?"), (60.0, ": is speed_rpm in Hz?"))
                     if abs(ratio / r - 1) < 0.05), "")
        raise InputError(f"{where}: speed and torque out of step: on the plateau the torque's strongest ripple "
                         f"({line.amplitude:.3g} N m) is at {line.freq_hz:.4g} Hz, {ratio:.3g} times the drum frequency "
                         f"{drum_hz:.4g} Hz that speed_rpm gives ({line.drum_amplitude:.3g} N m there){hint}; a drive "
                         f"record's speed and torque must come from one run, on one clock")
    if spans.turns < tr.MIN_TURNS - 1e-9:
        raise InputError(f"{where} has no constant-speed plateau long enough: its plateau at {spans.plateau_rpm:.4g} rpm "
                         f"holds {spans.turns:.3g} turns after its first {tr.SETTLE_S:g} s{units}; the unbalance needs "
                         f"{need}")
    stick = sticking_rpm(radius_m, gravity_m_s2)
    if spans.plateau_rpm < stick:
        raise InputError(f"{where}: the plateau at {spans.plateau_rpm:.4g} rpm is below the speed at which the laundry "
                         f"sticks to the drum ({stick:.4g} rpm at r = {radius_m:g} m, where w^2 r = g): below it the "
                         f"laundry tumbles and the torque's ripple is not its unbalance; hold the plateau above it")
    inertia = None
    ramp_rpm = ramp_start = None
    lag = None
    if spans.ramp is not None:
        win = tr.Window(p.mask | spans.ramp.mask | ((t >= p.start_s) & (t <= spans.ramp.end_s)), p.start_s,
                        spans.ramp.end_s)
        fit = tr.fit_inertia(t, s, q, psi, win, fs)
        inertia = fit if math.isfinite(fit.inertia_kg_m2) and fit.inertia_kg_m2 > 0 else None
        smooth, _ = tr.speed_slope(s, fs)
        ramp_rpm = float(np.max(smooth[spans.ramp.mask]))
        span = (t >= p.end_s) & (t <= spans.ramp.end_s)
        lag = _lag(t[span], s[span], spans.plateau_rpm, spans.ramp.start_s, ramp_rpm)
        if lag is not None:
            ramp_start, ramp_rpm = lag[1], lag[2]
        else:
            ramp_start = spans.ramp.start_s
    if lag is None and s[0] < tr.MIN_RPM:
        lag = _lag(t[t <= p.end_s], s[t <= p.end_s], 0.0, 0.0, spans.plateau_rpm)
    tau = float(lag[0]) if lag is not None else MEASUREMENT_TAU_S
    j = inertia.inertia_kg_m2 if inertia is not None else (inertia_kg_m2 or 0.0)
    ripple = tr.fit_ripple(t, q, psi, p, s, j)
    acc = None
    if record.acc_xz is not None:
        fx = tr.fit_ripple(t, record.acc_xz[:, 0], psi, p)
        fz = tr.fit_ripple(t, record.acc_xz[:, 1], psi, p)
        size = math.hypot(fx.amplitude_Nm, fz.amplitude_Nm)
        acc = (size, math.hypot(fx.sigma_Nm, fz.sigma_Nm))
    return Raw(record=record, spans=spans, ripple=ripple, inertia=inertia, gravity_m_s2=gravity_m_s2,
               unbalance_kg_m=ripple.amplitude_Nm / gravity_m_s2, unbalance_kg_m_sigma=ripple.sigma_Nm / gravity_m_s2,
               angle_rad=ripple.phase_rad, acc=acc, ramp_rpm=ramp_rpm, tau_s=tau,
               ramp_start_s=float(ramp_start) if ramp_start is not None else None)


def correction_profile(raw: Raw):
    """The measurement the twin repeats for a record's correction: its plateau speed from rest with the
    record's lag, its ramp (where it has one) at the time and to the speed the record's goes."""
    end = float(raw.record.t[-1] - raw.record.t[0])
    if raw.ramp_start_s is None or raw.ramp_rpm is None:
        return SpinProfile(kind="ramp", rpm=raw.plateau_rpm, tau_s=raw.tau_s, duration_s=end)
    start = min(max(raw.ramp_start_s, 0.5 * end), end - 0.05)
    return measurement_profile(raw.plateau_rpm, start, max(raw.ramp_rpm - raw.plateau_rpm, 0.0), end - start,
                               raw.tau_s)


@dataclasses.dataclass(frozen=True)
class UnbalanceEstimate:
    """What a drive record gives, corrected for the suspension's bias (see the module).

    unbalance_kg_m (m_u r) and unbalance_kg (at the machine's drum radius), each with its standard
    deviation from the fit's noise; angle_rad: where the unbalance sits on the drum at the record's
    start (from +x towards +z, the speed integrated from there; angle_offset_rad: the fit's phase less
    the true angle on the twin, taken out); inertia_kg_m2: the drum's spin
    inertia with its load (None without a ramp); bias: the twin's correction (gain: the fit's ripple
    over the true m_u g r on the twin at this estimate; inertia_offset: the fit's inertia less the
    twin's); raw: the uncorrected values; accelerometer: the unbalance from the tub's once-per-turn
    acceleration against the twin's at the estimate (None without ax, az).
    """

    raw: Raw
    unbalance_kg_m: float
    unbalance_kg_m_sigma: float
    radius_m: float
    inertia_kg_m2: float | None
    inertia_kg_m2_sigma: float | None
    gain: float
    inertia_offset_kg_m2: float | None
    accelerometer: tuple[float, float] | None
    sticking_rpm: float
    angle_offset_rad: float
    model: str
    machine: Machine

    @property
    def unbalance_kg(self) -> float:
        return self.unbalance_kg_m / self.radius_m

    @property
    def unbalance_kg_sigma(self) -> float:
        return self.unbalance_kg_m_sigma / self.radius_m

    @property
    def angle_rad(self) -> float:
        return math.remainder(self.raw.angle_rad - self.angle_offset_rad, 2 * math.pi)

    def as_dict(self) -> dict:
        raw, sp = self.raw, self.raw.spans
        out = {"unbalance_kg_m": self.unbalance_kg_m, "unbalance_kg_m_sigma": self.unbalance_kg_m_sigma,
               "unbalance_kg": self.unbalance_kg, "unbalance_kg_sigma": self.unbalance_kg_sigma,
               "inertia_kg_m2": self.inertia_kg_m2, "inertia_kg_m2_sigma": self.inertia_kg_m2_sigma,
               "unbalance_angle_rad": self.angle_rad, "radius_m": self.radius_m}
        if self.accelerometer is not None:
            out |= {"unbalance_acc_kg_m": self.accelerometer[0], "unbalance_acc_kg_m_sigma": self.accelerometer[1]}
        t0 = float(raw.record.t[0])
        out["windows"] = {"plateau_s": [sp.plateau.start_s + t0, sp.plateau.end_s + t0],
                          "ramp_s": [sp.ramp.start_s + t0, sp.ramp.end_s + t0] if sp.ramp else None,
                          "plateau_rpm": sp.plateau_rpm, "sticking_rpm": self.sticking_rpm}
        out["fit"] = {"ripple_Nm": raw.ripple.amplitude_Nm, "ripple_sigma_Nm": raw.ripple.sigma_Nm,
                      "twice_per_turn_Nm": raw.ripple.second_Nm, "mean_torque_Nm": raw.ripple.dc_Nm,
                      "residual_rms_Nm": raw.ripple.residual_Nm, "samples": raw.ripple.samples,
                      "gravity_m_s2": raw.gravity_m_s2,
                      "inertia_blocks": raw.inertia.blocks if raw.inertia else 0}
        out["raw"] = {"unbalance_kg_m": raw.unbalance_kg_m, "unbalance_kg_m_sigma": raw.unbalance_kg_m_sigma,
                      "inertia_kg_m2": raw.inertia.inertia_kg_m2 if raw.inertia else None}
        out["bias"] = {"gain": self.gain, "inertia_offset_kg_m2": self.inertia_offset_kg_m2,
                       "angle_offset_rad": self.angle_offset_rad,
                       "model": self.model, "machine": self.machine.as_dict(), "runs": CORRECTION_ITERATIONS,
                       "definition": "gain: the ripple the fit reads over the true m_u g r, on the twin running this "
                                     "record's plateau and ramp with the estimate as its unbalance; the estimate is "
                                     "the raw one over the gain. inertia_offset: the fit's inertia less the twin's"}
        out["record"] = raw.record.as_dict()
        return out


def _sim_options(twin, options, fs: float, design: Design, machine: Machine):
    from twin.sim.simulation import SimOptions

    options = options or SimOptions()
    options = dataclasses.replace(options, gravity=True, check_step="never")
    return drive_step(twin, options, fs, design, machine)


@dataclasses.dataclass(frozen=True)
class _Replay:
    """One correction run's fits over its record's windows: the unbalance it held (kg m), what the fit
    reads of it, the residuals, the inertia's, the accelerometer's once-per-turn size, the true inertia."""

    held_kg_m: float
    read_kg_m: float
    ripple: tr.RippleFit
    inertia: tr.InertiaFit | None
    acc: float | None
    inertia_kg_m2: float
    angle_rad: float


def _replay(raw: Raw, traj, sensor: DriveSensor, every: int, held: float, inertia_true: float) -> _Replay:
    """The fits of a correction run, over the record's own windows."""
    rec, _ = record_of(traj, sensor, every)
    n = min(rec.t.size, raw.record.t.size)
    t, s, q = rec.t[:n], rec.speed_rpm[:n], rec.torque_Nm[:n]
    psi = tr.drum_angle(t, s)
    sp = raw.spans

    def win(w: tr.Window) -> tr.Window:
        return tr.Window((t >= w.start_s - 1e-9) & (t <= w.end_s + 1e-9), w.start_s, w.end_s)

    inertia = tr.fit_inertia(t, s, q, psi, win(raw.inertia_window), rec.fs_hz) if raw.inertia is not None else None
    j = inertia.inertia_kg_m2 if inertia is not None and inertia.inertia_kg_m2 > 0 else raw.ripple.inertia_kg_m2
    ripple = tr.fit_ripple(t, q, psi, win(sp.plateau), s, j)
    acc = None
    if raw.acc is not None:
        a = traj.acc[np.arange(0, traj.t.size, every)][:n]
        acc = math.hypot(tr.fit_ripple(t, a[:, 0], psi, win(sp.plateau)).amplitude_Nm,
                         tr.fit_ripple(t, a[:, 2], psi, win(sp.plateau)).amplitude_Nm)
    return _Replay(held, ripple.amplitude_Nm / raw.gravity_m_s2, ripple, inertia, acc, inertia_true,
                   traj.machine.unbalance_angle_rad)


def _replays(raws: Sequence[Raw], held: dict[int, float], twin, design: Design, machine: Machine, options,
             sensor: DriveSensor, inertia: DrumInertia) -> dict[int, _Replay]:
    """The correction runs of the records in `held` (index: the unbalance in kg m each is to hold),
    batched into one simulate call per sample rate and duration. A run the twin cannot complete (its
    drum misses the record's speeds with that much unbalance) is repeated at half the unbalance, up to
    RETRIES times, before the record is refused. inertia: the machine's drum inertia line (DrumInertia.of)."""
    from twin.sim.simulation import simulate

    r = machine.unbalance_radius_m
    out: dict[int, _Replay] = {}
    todo = dict(held)
    for attempt in range(RETRIES + 1):
        groups: dict[tuple[float, float], list[int]] = {}
        for i in todo:
            groups.setdefault((raws[i].record.fs_hz, float(raws[i].record.t[-1] - raws[i].record.t[0])), []).append(i)
        failed: dict[int, str] = {}
        for (fs, _), members in groups.items():
            opts, every = _sim_options(twin, options, fs, design, machine)
            machines = [machine.replace(unbalance_mass_kg=max(todo[i] / r, MIN_SIM_KG),
                                        unbalance_angle_rad=raws[i].angle_rad) for i in members]
            trajs = simulate(twin, design, machines, [correction_profile(raws[i]) for i in members], opts,
                             detail="drive")
            for i, m, traj in zip(members, machines, trajs):
                if traj.ok:
                    out[i] = _replay(raws[i], traj, sensor, every, m.unbalance_mass_kg * r, inertia.at(design, m))
                else:
                    failed[i] = f"{traj.status}: {traj.message}"
        if not failed:
            return out
        if attempt == RETRIES:
            i, why = next(iter(failed.items()))
            raise InputError(f"record {raws[i].record.source!r}: the twin cannot run its measurement on {twin.where} with "
                             f"an unbalance near the one its torque gives ({why}); the bias cannot be corrected")
        todo = {i: 0.5 * todo[i] for i in failed}
    return out


def _next(raw: float, a: _Replay, b: _Replay | None) -> float:
    """The next unbalance to hold: the secant through the last two runs towards the one whose fit reads
    the record's raw value (the fixed point raw / gain with one run, or where the secant is unsafe)."""
    fixed = a.held_kg_m * raw / a.read_kg_m if a.read_kg_m > 0 else raw
    if b is None or b.read_kg_m == a.read_kg_m:
        return fixed
    step = a.held_kg_m + (raw - a.read_kg_m) * (a.held_kg_m - b.held_kg_m) / (a.read_kg_m - b.read_kg_m)
    return step if 0.25 * fixed <= step <= 4.0 * fixed else fixed


def check_units(raw: Raw, twin, design: Design, machine: Machine, inertia: DrumInertia | None = None) -> None:
    """InputError when the raw fits cannot be this machine's: an unbalance over MAX_GROUP_SHARE of its
    group's mass, or a ramp's inertia outside INERTIA_RANGE of its drum's with that unbalance (a torque
    or a speed in other units; the suspension's bias is far smaller than these bounds). inertia: the
    machine's DrumInertia where the caller checks many records (else one compile)."""
    where = f"record {raw.record.source!r}"
    r = machine.unbalance_radius_m
    u = raw.unbalance_kg_m / r
    if u > MAX_GROUP_SHARE * machine.group_mass_kg:
        raise InputError(f"{where}: its torque ripple ({raw.ripple.amplitude_Nm:.4g} N m) gives an unbalance of "
                         f"{u:.4g} kg at r = {r:g} m, more than half of this machine's {machine.group_mass_kg:.4g} kg "
                         f"group: is torque_Nm in N m?")
    if raw.inertia is not None:
        j = raw.inertia.inertia_kg_m2
        loaded = machine.replace(unbalance_mass_kg=max(u, MIN_SIM_KG))
        model_j = inertia.at(design, loaded) if inertia else drum_inertia(twin, design, loaded)
        lo, hi = INERTIA_RANGE
        if not lo * model_j <= j <= hi * model_j:
            raise InputError(f"{where}: its ramp gives a spin inertia of {j:.4g} kg m^2, outside {lo:g} to {hi:g} "
                             f"times this model's drum with that load ({model_j:.4g} kg m^2): are torque_Nm in N m "
                             f"and speed_rpm in rpm?")


def correct(raws: Sequence[Raw], twin, design: Design, machine: Machine, options=None,
            sensor: DriveSensor | None = None, iterations: int = CORRECTION_ITERATIONS) -> list[UnbalanceEstimate]:
    """Each raw estimate corrected on the twin (see the module): `iterations` runs per record, batched
    across records (one simulate call per iteration), each holding the unbalance the last two runs'
    secant points to (the first: the raw value). The uncertainty is the fit's for the residual the
    last run does not explain (the record's residual less the run's: the noise, not the suspension's
    own motion, which the twin reproduces). sensor: the drive's speed reading the runs go through
    (its noise and quantisation left out; default DriveSensor())."""
    sensor = dataclasses.replace(sensor or DriveSensor(), torque_noise_Nm=0.0, torque_bits=0)
    r = machine.unbalance_radius_m
    inertia = DrumInertia.of(twin, design, machine)  # one line for every record's runs
    for raw in raws:
        check_units(raw, twin, design, machine, inertia)
    n = len(raws)
    last: list[_Replay | None] = [None] * n
    before: list[_Replay | None] = [None] * n
    held = {i: raw.unbalance_kg_m for i, raw in enumerate(raws)}
    for _ in range(max(1, iterations)):
        runs = _replays(raws, held, twin, design, machine, options, sensor, inertia)
        for i, run in runs.items():
            before[i], last[i] = last[i], run
        held = {i: _next(raws[i].unbalance_kg_m, last[i], before[i]) for i in range(n)}
    stick = sticking_rpm(r, raws[0].gravity_m_s2) if raws else float("nan")
    out = []
    for i, raw in enumerate(raws):
        run, u = last[i], held[i]
        gain = raw.unbalance_kg_m / u if u > 0 else 1.0
        k = min(raw.ripple.residual.size, run.ripple.residual.size)
        sigma = raw.ripple.sigma_of(raw.ripple.residual[:k] - run.ripple.residual[:k]) / raw.gravity_m_s2 / gain
        j = js = offset = None
        if raw.inertia is not None and run.inertia is not None:
            offset = run.inertia.inertia_kg_m2 - run.inertia_kg_m2
            j = raw.inertia.inertia_kg_m2 - offset
            kb = min(raw.inertia.residual.size, run.inertia.residual.size)
            js = raw.inertia.sigma_of(raw.inertia.residual[:kb] - run.inertia.residual[:kb])
        acc = None
        if raw.acc is not None and run.acc:
            acc = (run.held_kg_m * raw.acc[0] / run.acc, run.held_kg_m * raw.acc[1] / run.acc)
        out.append(UnbalanceEstimate(raw=raw, unbalance_kg_m=u, unbalance_kg_m_sigma=sigma, radius_m=r,
                                     inertia_kg_m2=j, inertia_kg_m2_sigma=js, gain=gain, inertia_offset_kg_m2=offset,
                                     accelerometer=acc, sticking_rpm=stick,
                                     angle_offset_rad=math.remainder(run.ripple.phase_rad - run.angle_rad, 2 * math.pi),
                                     model=twin.where, machine=machine))
    return out


TABLE_MASSES_KG = (0.05, 0.1) + tuple(round(0.2 * i, 10) for i in range(1, 13))  # 0.05 ... 2.4 kg


@dataclasses.dataclass(frozen=True)
class BiasTable:
    """The suspension's bias of one measurement on one machine, computed once on the twin (what a
    controller's firmware would hold for its plateau): for each unbalance held (kg m), what the fit
    reads, the inertia's offset and the fit's angle offset, at the machine's own angle and axial
    offset. correct() interpolates it for records of that same measurement; the uncertainty is the
    fit's for the white part of the residual (RippleFit.sigma_white_Nm). Faster than correct()'s
    runs per record, and blind to what the angle changes (within 0.45 % on washer2d and
    washer3d_floor at 90 rpm; the axial offset up to 3.4 %: scripts/bias_blindness.py, docs/unbalance.md)."""

    held_kg_m: np.ndarray
    read_kg_m: np.ndarray
    inertia_offset_kg_m2: np.ndarray
    angle_offset_rad: np.ndarray
    model: str
    machine: Machine

    @classmethod
    def compute(cls, twin, design: Design, machine: Machine, profile: SpinProfile, masses_kg=TABLE_MASSES_KG,
                options=None, sensor: DriveSensor | None = None) -> "BiasTable":
        from twin.sim.simulation import simulate

        sensor = dataclasses.replace(sensor or DriveSensor(), torque_noise_Nm=0.0, torque_bits=0)
        opts, every = _sim_options(twin, options, sensor.fs_hz, design, machine)
        machines = [machine.replace(unbalance_mass_kg=m) for m in masses_kg]
        trajs = simulate(twin, design, machines, profile, opts, detail="drive")
        g = float(np.linalg.norm(twin.gravity_vector(True)))
        r = machine.unbalance_radius_m
        held, read, joff, aoff = [], [], [], []
        inertia = DrumInertia.of(twin, design, machine)
        for m, traj in zip(machines, trajs):
            if not traj.ok:
                raise InputError(f"the twin's measurement on {twin.where} with {m.unbalance_mass_kg:g} kg failed "
                                 f"({traj.status}: {traj.message}); no bias table")
            raw = raw_estimate(record_of(traj, sensor, every)[0], r, g, where=f"the twin's measurement with "
                                                                                 f"{m.unbalance_mass_kg:g} kg")
            held.append(m.unbalance_mass_kg * r)
            read.append(raw.unbalance_kg_m)
            joff.append(raw.inertia.inertia_kg_m2 - inertia.at(design, m) if raw.inertia else np.nan)
            aoff.append(math.remainder(raw.angle_rad - m.unbalance_angle_rad, 2 * math.pi))
        if np.any(np.diff(read) <= 0):
            raise InputError(f"the fit on {twin.where} does not read more for a heavier unbalance at this measurement "
                             f"(reads {', '.join(f'{x:.4g}' for x in read)} kg m): no bias table")
        return cls(np.array(held), np.array(read), np.array(joff), np.array(aoff), twin.where, machine)

    def unbalance_of(self, read_kg_m: float) -> float:
        """The unbalance (kg m) whose fit reads read_kg_m: interpolated, the end gains beyond the table."""
        h, r = self.held_kg_m, self.read_kg_m
        if read_kg_m <= r[0]:
            return read_kg_m * h[0] / r[0]
        if read_kg_m >= r[-1]:
            return read_kg_m * h[-1] / r[-1]
        return float(np.interp(read_kg_m, r, h))

    def correct(self, raws: Sequence[Raw]) -> list[UnbalanceEstimate]:
        out = []
        r = self.machine.unbalance_radius_m
        for raw in raws:
            u = self.unbalance_of(raw.unbalance_kg_m)
            gain = raw.unbalance_kg_m / u if u > 0 else 1.0
            j = js = offset = None
            if raw.inertia is not None and np.all(np.isfinite(self.inertia_offset_kg_m2)):
                offset = float(np.interp(u, self.held_kg_m, self.inertia_offset_kg_m2))
                j = raw.inertia.inertia_kg_m2 - offset
                js = raw.inertia.sigma_white_kg_m2
            out.append(UnbalanceEstimate(raw=raw, unbalance_kg_m=u,
                                         unbalance_kg_m_sigma=raw.ripple.sigma_white_Nm / raw.gravity_m_s2 / gain,
                                         radius_m=r, inertia_kg_m2=j, inertia_kg_m2_sigma=js, gain=gain,
                                         inertia_offset_kg_m2=offset, accelerometer=None,
                                         sticking_rpm=sticking_rpm(r, raw.gravity_m_s2),
                                         angle_offset_rad=float(np.interp(u, self.held_kg_m, self.angle_offset_rad)),
                                         model=self.model, machine=self.machine))
        return out


def estimate_unbalance(record: DriveRecord, twin, design: Design | None = None, machine: Machine | None = None,
                       options=None, sensor: DriveSensor | None = None,
                       iterations: int = CORRECTION_ITERATIONS) -> UnbalanceEstimate:
    """The unbalance and inertia of one drive record on this model and machine (the module's steps)."""
    design = design or twin.design
    machine = machine or twin.machine
    g = float(np.linalg.norm(twin.gravity_vector(True)))
    raw = raw_estimate(record, machine.unbalance_radius_m, g, inertia_kg_m2=drum_inertia(twin, design, machine))
    return correct([raw], twin, design, machine, options, sensor, iterations)[0]
