"""Headless batched simulation: many (design, machine) pairs through their spin profiles, in one
multi-threaded mujoco.rollout per chunk, on one of two runners: the many-world engine
(twin.sim.engine, the default) or one compiled model per design (twin.sim.reference).

Each run is checked before it is trusted (twin.sim.checks): a run MuJoCo reset, with a non-finite
state, a tub that leaves the cabinet or a drum that leaves its command wildly is `diverged`; a drum
that misses its spin profile by more than SPEED_TOLERANCE is `speed_not_reached`; a run whose step
lies outside the envelope the convergence study validated is repeated at half the step and is
`step_not_converged` when the two disagree by more than STEP_TOLERANCE.

The pieces live by job: options (SimOptions), rollout, trajectories, checks; this module is the
front door (broadcasting, and the choice of runner) and keeps their names importable from here.
"""

from __future__ import annotations

from collections.abc import Callable, Sequence

from twin.core.design import Design
from twin.core.errors import InputError
from twin.core.machine import Machine
from twin.core.profiles import SpinProfile
from twin.core.runs import Runs, pairs, profiles_for  # noqa: F401
from twin.core.trajectory import Trajectory
from twin.model.twin_model import TwinModel, default_machine
from twin.sim import engine, feedback, reference
from twin.sim.checks import (DIVERGED_EXCURSION_M, DIVERGED_SPIN_ERROR, ENVELOPE, FRICTION_ENVELOPE,  # noqa: F401
                             SPEED_TOLERANCE, STEP_TOLERANCE, check_measures, check_steps, in_envelope,
                             servo_too_coarse, step_numbers)
from twin.sim.options import CHECK_STEP, ENGINES, SimOptions, has_constraints, has_friction, options_into  # noqa: F401
from twin.sim.runnable import check_runs
from twin.sim.rollout import SETTLE_S, build_models, rollout, rollout_designs, spin_control  # noqa: F401
from twin.sim.trajectories import trajectories  # noqa: F401

__all__ = ["CHECK_STEP", "DIVERGED_EXCURSION_M", "DIVERGED_SPIN_ERROR", "ENGINES", "ENVELOPE", "FRICTION_ENVELOPE",
           "RUNNERS", "Runs", "SETTLE_S", "SPEED_TOLERANCE", "STEP_TOLERANCE", "SimOptions", "Trajectory", "broadcast_runs",
           "build_models", "check_measures", "check_steps", "has_constraints", "has_friction", "in_envelope",
           "options_into", "pairs", "profiles_for", "rollout", "rollout_designs", "servo_too_coarse", "simulate", "spin_control",
           "step_numbers", "trajectories"]

# The two runners: (twin, designs, machines, profiles, options, progress), inputs already broadcast.
RUNNERS = {"worlds": engine.simulate, "models": reference.simulate}


def broadcast_runs(designs, machines, profile) -> tuple[list, list, list[SpinProfile]]:
    """Designs, machines and profiles of equal length: any of them given once is repeated (Runs.of)."""
    return Runs.of(designs, machines, profile).lists()


def simulate(twin: TwinModel, designs: Sequence[Design] | Design | None = None,
             machines: Sequence[Machine] | Machine | None = None,
             profile: SpinProfile | Sequence[SpinProfile] | None = None, options: SimOptions | None = None,
             progress: Callable[[int], None] | None = None, detail: str = "full") -> list[Trajectory]:
    """Simulate every (design, machine) pair through the spin profile; one list entry per pair.

    A single design or machine is broadcast against a list of the other. Designs run in chunks of
    options.chunk, each chunk one mujoco.rollout over all threads. progress(n) is called after
    each chunk with the number of designs just finished. profile may also be a list, one per pair
    (twin.core.runs: the one broadcast). A model whose dampers follow a feedback law runs on
    twin.sim.feedback (the law needs the run's sensors: stepped from Python). detail "drive" leaves out
    what a drive record does not read (the elements' tensions, the cabinet's loads on its feet:
    twin.sim.trajectories), for the drive's measurement runs.
    """
    options = options or SimOptions()
    runs = Runs.of(designs, machines, profile, twin.design, default_machine(twin))
    check_runs(twin, runs, options)  # every refusal before the work
    designs, machines, profiles = runs.lists()
    if not profiles:
        return []
    if detail not in ("full", "drive"):
        raise InputError(f"detail must be 'full' or 'drive', got {detail!r}")
    return runner_for(twin, options)(twin, designs, machines, profiles, options, progress, detail=detail)


def runner_for(twin: TwinModel, options: SimOptions):
    """The runner of a model and options: the feedback stepper for a feedback law, else the engine's."""
    if options.engine == "warp":
        from twin.sim import warp_engine

        warp_engine.refuse_unsupported(twin)
    if twin.contract.control is not None and twin.contract.control.feedback:
        return feedback.simulate
    if options.engine == "warp":  # imported when used: MuJoCo Warp is an optional extra
        from twin.sim import warp_engine

        return warp_engine.simulate
    return RUNNERS[options.engine]
