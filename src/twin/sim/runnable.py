"""What runs must satisfy before any of them starts: values the model can run
(twin.model.admissible), and a controlled damper's law that the step and the run can carry out.

check_runs is the front door's check (simulate, evaluate, every backend's evaluate, over every run of
the call, so no refusal comes half-way through the work); the study planners (sweep, optimize) call
the same rules over their whole plan.

The law's numbers the step and the run must resolve:
- tau_s, the damper's response time: MuJoCo integrates its first-order filter with the integrator's
  own step, stable while dt / tau_s stays below FILTER_STABLE (RK4's real-axis stability limit; the
  others advance activations by an Euler step). Beyond it the damper's state oscillates and grows
  until the run diverges (measured: RK4 at 5 ms is stable at dt / tau_s = 2.76 and diverges at 2.8;
  Euler and implicitfast at 1 ms diverge at 2.1). The convergence study validated dt / tau_s <= 1.
- a feedback law's sample rate: at most one sample per step, and above twice the drum's top
  frequency (the tub moves at the drum's frequency: fewer samples alias what the law must see);
- its delay: shorter than the run, or no command it computes ever acts.
"""

from __future__ import annotations

from twin.core.errors import InputError
from twin.core.profiles import SpinProfile
from twin.core.runs import Runs
from twin.model import admissible
from twin.model.twin_model import TwinModel
from twin.sim.options import SimOptions

FILTER_STABLE = {"rk4": 2.785, "euler": 2.0, "implicit": 2.0, "implicitfast": 2.0}  # largest stable dt / tau_s
VALIDATED_CONTROL = 1.0  # dt / tau_s the convergence study validated (twin.sim.checks.ENVELOPE "control")


def law_problem(twin: TwinModel, values: dict[str, float], profile: SpinProfile, options: SimOptions) -> str | None:
    """Why a controlled damper's law with these parameter values (TwinModel.control_values) cannot be
    carried out at this step through this profile, or None."""
    dt = options.timestep(twin)
    integrator = options.integrator_of(twin)
    tau = values.get("tau_s")
    limit = FILTER_STABLE.get(integrator)
    if tau is not None and limit is not None and dt / tau >= limit:
        fix = tau / VALIDATED_CONTROL
        return (f"the controlled dampers' response time tau_s = {tau:g} s is shorter than the step resolves: "
                f"{integrator} at dt = {dt:g} s integrates its filter unstably from dt / tau_s = {limit:g} on (here "
                f"{dt / tau:.3g}), and the run would diverge; give `timestep_s={fix:g}` or less (dt <= tau_s, "
                "the validated envelope), or a longer tau_s")
    hz = values.get("sample_hz")
    if hz is not None:
        if hz > 1.0 / dt * (1 + 1e-9):
            return (f"the feedback law's sample_hz = {hz:g} Hz is faster than the step: it samples at most once "
                    f"per step, {1.0 / dt:g} Hz at dt = {dt:g} s; give sample_hz <= {1.0 / dt:g} Hz or "
                    f"`timestep_s={1.0 / hz:g}` or less")
        top_hz = profile.top_rpm / 60.0
        if hz <= 2.0 * top_hz:
            return (f"the feedback law's sample_hz = {hz:g} Hz cannot follow the tub, which moves at the drum's "
                    f"frequency, up to {top_hz:.3g} Hz in this run ({profile.top_rpm:g} rpm): sample faster "
                    f"than {2.0 * top_hz:.3g} Hz")
    delay = values.get("delay_s")
    if delay is not None and delay >= profile.duration_s:
        return (f"the feedback law's delay_s = {delay:g} s is not shorter than the run ({profile.duration_s:g} s): "
                "no command it computes would act")
    return None


def check_laws(twin: TwinModel, value_sets, profiles, options: SimOptions) -> None:
    """InputError for the first (law parameter values, profile) pair the step or the run cannot carry out."""
    if twin.contract.control is None:
        return
    for values in value_sets:
        for p in profiles:
            bad = law_problem(twin, values, p, options)
            if bad:
                raise InputError(bad)


def check_runs(twin: TwinModel, runs: Runs, options: SimOptions) -> None:
    """InputError, before any run starts, unless every run's design and machine are values the model
    can run (twin.model.admissible: declared ranges unless options.beyond_declared) and its law can be
    carried out at this step through its profile."""
    if not len(runs):
        return
    admissible.check_designs(twin, runs.designs, free=options.beyond_declared)
    for m in dict.fromkeys(runs.machines):
        admissible.check_machine(twin, m)
    if twin.contract.control is not None:
        laws = {tuple(sorted(twin.control_values(d).items())) for d in dict.fromkeys(runs.designs)}
        check_laws(twin, [dict(v) for v in sorted(laws)], runs.distinct_profiles(), options)
