"""twin modes: natural frequencies, mode shapes, damping ratios and critical spin speeds."""

from __future__ import annotations

import math
from typing import TYPE_CHECKING

import numpy as np

from twin.cli import common
from twin.core.errors import InputError
from twin.core.output import write_json

if TYPE_CHECKING:
    from twin.studies import modes as modes_mod


def add_parser(sub):
    p = sub.add_parser(
        "modes", description="Linearise the tub about equilibrium (drum held) from the MuJoCo model and print "
                    "its modes and the spin speeds that excite them; --sweep cross-checks them against "
                    "the resonance of a slow run-up and run-down.")
    common.add_model_args(p)
    p.add_argument("--gravity", dest="gravity", action="store_const", const=True, default=None,
                   help="with gravity (default: the model's <option>): the springs' preload adds transverse "
                        "stiffness T/l")
    p.add_argument("--no-gravity", dest="gravity", action="store_const", const=False, help="without gravity")
    g = p.add_argument_group("cross-check")
    g.add_argument("--sweep", action="store_true", help="also simulate a slow sweep and find its resonances")
    g.add_argument("--sweep-rpm", type=float, default=400.0, help="top speed of the sweep (default %(default)s)")
    g.add_argument("--sweep-s", type=float, default=240.0, help="duration of each sweep in s (default %(default)s)")
    common.add_output_args(g, json="write the matrices, modes (and sweep peaks) as JSON")
    p.set_defaults(run=run)


def format_table(modal: modes_mod.Modal, peaks: dict | None) -> str:
    labels = modal.modes[0].labels if modal.modes else ("x", "z")
    lines = [f"linearised about equilibrium, drum held ({', '.join(labels)}):",
             f"  M = {np.array2string(modal.mass + 0.0, precision=4, suppress_small=True)} kg".replace("\n", " "),
             f"  K = {np.array2string(np.where(np.abs(modal.stiffness) < 1e-9, 0.0, modal.stiffness), precision=2, suppress_small=True)} N/m".replace("\n", " "),
             f"  C = {np.array2string(np.where(np.abs(modal.damping) < 1e-9, 0.0, modal.damping), precision=3, suppress_small=True)} N s/m".replace("\n", " "),
             "",
             f"  {'mode':<9}{'f_n (Hz)':>10}{'f_d (Hz)':>10}{'zeta':>8}  {'shape (' + ', '.join(labels) + ')':<{8 * len(labels) + 2}}"
             f"{'critical rpm':>14}{'peak rpm':>10}" + (f"{'sweep rpm':>11}" if peaks else "")]
    for i, m in enumerate(modal.modes, 1):
        shape = "(" + ", ".join(f"{v:+.3f}" for v in m.shape) + ")"
        row = (f"  {f'{i} ({m.axis})':<9}{m.natural_hz:10.4f}{m.damped_hz:10.4f}{m.damping_ratio:8.4f}  "
               f"{shape:<{8 * len(labels) + 2}}{m.critical_rpm:14.2f}{m.peak_rpm:10.2f}")
        if peaks:
            row += (f"{peaks[m.axis].rpm:11.2f}" if math.isfinite(m.peak_rpm) and m.axis in peaks
                    else f"{'(no peak)':>11}")
        lines.append(row)
    lines.append("\ncritical rpm: spin frequency = natural frequency; peak rpm: largest response to the "
                 "rotating unbalance, f_n / sqrt(1 - 2 zeta^2)")
    if peaks:
        lines.append("sweep rpm: mean of the envelope peaks on the slow run-up ("
                     + ", ".join(f"{a} {p.up_rpm:.2f}" for a, p in peaks.items()) + ") and run-down ("
                     + ", ".join(f"{a} {p.down_rpm:.2f}" for a, p in peaks.items()) + ")")
    if modal.damping_coupling > 1e-6:
        lines.append(f"note: damping couples the modes ({modal.damping_coupling:.3g}); zeta is the modal "
                     "approximation, the poles are exact")
    return "\n".join(lines)


def run(args) -> int:
    from twin.studies import modes as modes_mod
    from twin.sim.simulation import SimOptions

    twin, design, machine = common.model_design_machine(args)
    common.check_outputs(args)
    if args.sweep and not (math.isfinite(args.sweep_rpm) and args.sweep_rpm > 0):
        raise InputError(f"--sweep-rpm must be > 0, got {args.sweep_rpm}")
    if args.sweep and not (math.isfinite(args.sweep_s) and args.sweep_s > 0):
        raise InputError(f"--sweep-s must be > 0 s, got {args.sweep_s}")
    modal = modes_mod.modes(twin, design, machine, gravity=args.gravity)
    peaks = None
    if args.sweep:
        if any(m.natural_hz == 0 for m in modal.modes):
            raise InputError("--sweep needs every mode to have a restoring force; this design has a rigid "
                             "mode (e.g. vertical springs without --gravity), so the tub would drift")
        finite = [m.peak_rpm for m in modal.modes if math.isfinite(m.peak_rpm)]
        top = max(finite) if finite else max(m.critical_rpm for m in modal.modes)
        if args.sweep_rpm < 1.5 * top:
            raise InputError(f"--sweep-rpm {args.sweep_rpm:g} must be at least 1.5x the highest peak speed "
                             f"({top:.1f} rpm) so the run-up passes every resonance")
        peaks = modes_mod.sweep_resonances(twin, design, machine, args.sweep_rpm, args.sweep_s,
                                           SimOptions(gravity=args.gravity))
    if args.json:
        write_json(args.json, {
            "design": design.as_dict(), "machine": machine.as_dict(),
            "gravity": bool(twin.gravity_vector(args.gravity).any()),
            "mass_kg": modal.mass, "stiffness_N_m": modal.stiffness, "damping_N_s_m": modal.damping,
            "modes": [m.as_dict() for m in modal.modes],
            "poles_real": modal.poles.real, "poles_imag": modal.poles.imag,
            "sweep": None if peaks is None else {a: {"up_rpm": p.up_rpm, "down_rpm": p.down_rpm, "rpm": p.rpm}
                                                for a, p in peaks.items()}})
    print(format_table(modal, peaks))
    return 0
