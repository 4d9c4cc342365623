"""What a model file holds, checked against the contract: parts, masses, variables, sensors, modes."""

from __future__ import annotations

import dataclasses
from pathlib import Path


from twin.core.errors import ModelError
from twin.model.twin_model import spec_from, integrator_name, load_model, resolve_model_path


@dataclasses.dataclass
class Report:
    """inspect_model's answer: ok with the facts, or the full list of problems."""

    path: str
    ok: bool
    problems: list[str]
    facts: dict

    def text(self) -> str:
        if not self.ok:
            return "\n".join([f"{self.path}: does not meet the twin contract ({len(self.problems)} problem"
                              f"{'s' if len(self.problems) != 1 else ''}):"] + [f"  - {p}" for p in self.problems])
        f = self.facts
        lines = [f"{self.path}: model '{f['model']}' meets the twin contract", "",
                 "parts: " + ", ".join(f"{k} '{v}'" for k, v in f["parts"].items()),
                 f"tub: {f['tub_motion']}; cabinet: {f['cabinet']}; gravity: {f['gravity']}",
                 "masses (kg): " + ", ".join(f"{k} {v:.4g}" for k, v in f["masses_kg"].items()),
                 f"integration: {f['integrator']} at {f['timestep_s']:g} s (the model's <option>); rest lengths: "
                 f"{f['rest_length']}" + (" (the drawn pose is the equilibrium)" if f["rest_length"] == "equilibrium"
                                          else f" (rest pose offset {', '.join(f'{x:+.4g}' for x in f['rest_offset'])})"),
                 "",
                 f"{'element':<16}{'kind':<8}{'tub site':<20}{'anchor site':<23}{'vector x y z (m)':<26}"
                 f"{'k (N/m)':>10}{'c (N s/m)':>10}{'friction (N)':>13}"]
        for e in f["elements"]:
            v = " ".join(f"{c:+.4f}" for c in e["vector_m"])
            lines.append(f"{e['name']:<16}{e['kind']:<8}{e['tub_site']:<20}{e['cabinet_site']:<23}{v:<26}"
                         f"{e['stiffness_N_m']:>10.5g}{e['damping_N_s_m']:>10.5g}{e['frictionloss_N']:>13.5g}")
        if f.get("control"):
            law = f["control"]
            lines += ["", f"semi-active dampers {', '.join(law['dampers'])}: law {law['law']}, "
                      + "  ".join(f"{k}={v:g}" for k, v in law["parameters"].items())
                      + " (c(t) = c_low + (c_high - c_low) s, ds/dt = (u - s)/tau_s; actuators "
                      + ", ".join(law["actuators"]) + ")"]
        lines += ["", "design (from the XML): " + "  ".join(f"{k}={v:.6g}" for k, v in f["design"].items()),
                  "machine (from the XML): " + "  ".join(f"{k}={v:.6g}" for k, v in f["machine"].items()), "",
                  "design variables (name = value: targets; range):"]
        width = max([4] + [len(n) for n in f["variables"]])
        for name, g in f["variables"].items():
            rng = (f"{len(g['levels'])} levels {g['levels'][0]:.6g} .. {g['levels'][-1]:.6g}" if "levels" in g
                   else f"continuous [{g['low']:.6g}, {g['high']:.6g}]" if "low" in g else "no range")
            unit = f" {g['unit']}" if g["unit"] else ""
            lines.append(f"  {name:<{width}} = {g['value']:.6g}{unit}: {' '.join(g['targets'])}; {rng} ({g['source']})")
        for note in f["notes"]:
            lines.append(f"  note: {note}")
        lines += ["", f"sensors in the XML: {', '.join(f['sensors_in_xml']) or 'none'}",
                  f"sensors twin adds: {', '.join(f['sensors_added']) or 'none'}", "",
                  f"modes (linearised about equilibrium, drum held; {', '.join(f['mode_dofs'])}):",
                  f"  {'mode':<9}{'f_n (Hz)':>10}{'zeta':>9}{'critical rpm':>14}"]
        for i, m in enumerate(f["modes"], 1):
            label = f"{i} ({m['axis']})"
            lines.append(f"  {label:<9}{m['natural_hz']:10.4f}{m['damping_ratio']:9.4f}{m['critical_rpm']:14.2f}")
        return "\n".join(lines)


def inspect_model(path: str | Path | None) -> Report:
    """Check a model file against the contract and describe it; problems are collected, not raised."""
    p = resolve_model_path(path)
    try:
        twin = load_model(p)
    except ModelError as e:
        return Report(str(p), False, e.problems, {})
    from twin.studies.modes import modes

    c = twin.contract
    model = twin.compile(twin.design, twin.machine)  # the file as written: its own machine
    plain = spec_from(twin.xml, twin.where, twin.files)
    in_xml = sorted(s.name for s in plain.sensors)
    added = sorted(s.name for s in twin.spec().sensors if s.name not in set(in_xml))
    tub, ub, cab = (model.body(n).id for n in (c.tub, c.unbalance, c.cabinet))
    masses = {"group": float(model.body_subtreemass[tub]), "tub": float(model.body_mass[tub]),
              "unbalance": float(model.body_mass[ub]),
              "other group bodies": float(model.body_subtreemass[tub] - model.body_mass[tub] - model.body_mass[ub])}
    if c.cabinet_free:
        masses["cabinet"] = float(model.body_mass[cab])
    elements = []
    for e in c.elements:
        t = model.tendon(e.name)
        elements.append({"name": e.name, "kind": e.kind, "tub_site": e.tub_site, "cabinet_site": e.cabinet_site,
                         "vector_m": [float(v) for v in twin.geometry.cabinet_sites[e.name]
                                      - twin.geometry.tub_sites[e.name]],
                         "stiffness_N_m": float(model.tendon_stiffness[t.id]),
                         "damping_N_s_m": float(model.tendon_damping[t.id]),
                         "frictionloss_N": float(model.tendon_frictionloss[t.id]),
                         "rest_length_m": float(model.tendon_lengthspring[t.id][0])})
    from twin.core.space import PAPER_LEVELS

    variables = {}
    for v in twin.variables:
        if v.levels is not None:
            rng, source = {"levels": list(v.levels)}, "declared levels"
        elif v.bounds is not None:
            rng, source = {"low": v.bounds[0], "high": v.bounds[1]}, "declared bounds"
        elif v.name in PAPER_LEVELS:
            rng, source = {"levels": list(PAPER_LEVELS[v.name])}, "paper levels (not declared)"
        else:
            rng, source = {}, "no range declared (optimize and --grid model need one)"
        if v.levels is not None and v.bounds is not None:
            rng["bounds"] = list(v.bounds)
        variables[v.name] = rng | {"source": source, "unit": v.unit, "value": twin.design[v.name],
                                   "targets": [t.text for t in v.targets],
                                   "implied": v.implied}
    rest = twin.rest_pose(model)
    from twin.model.statics import sag

    modal = modes(twin, twin.design, twin.machine)
    labels = modal.modes[0].labels if modal.modes else ()
    facts = {
        "model": twin.name, "parts": {"tub": c.tub, "drum joint": c.drum_joint, "spin actuator": c.spin_actuator,
                                      "unbalance": c.unbalance, "cabinet": c.cabinet},
        "tub_motion": ("free (6 DOF)" if c.tub_free else "planar slides and roll" if c.tub_rotates
                       else "planar slides"),
        "cabinet": f"on feet {', '.join(c.feet)}" if c.cabinet_free else "fixed to the ground",
        "gravity": ("on: " if twin.options.gravity_on else "off: ") + "the model's <option>"
                   + (" (the model needs it)" if c.needs_gravity else ""),
        "rest_length": c.rest_length, "rest_offset": list(sag(model, rest, tub)),
        "notes": list(c.notes),
        "masses_kg": masses, "elements": elements, "design": twin.design.as_dict(),
        "control": None if c.control is None else {"law": c.control.law, "dampers": list(c.control.dampers),
                                                   "parameters": c.control.values,
                                                   "actuators": list(c.control.actuators)},
        "machine": twin.machine.as_dict(), "variables": variables, "sensors_in_xml": in_xml,
        "sensors_added": added, "mode_dofs": list(labels), "modes": [m.as_dict() for m in modal.modes],
        "timestep_s": float(model.opt.timestep), "integrator": integrator_name(model.opt.integrator),
    }
    return Report(str(p), True, [], facts)


