"""twin: a MuJoCo digital twin of a horizontal-axis washing machine's suspension.

The API, by layer (each layer imports only the ones above it in this list):

core: the vocabulary, numpy and scipy, no MuJoCo (twin.core)
    Design, PRESETS, preset      a suspension design: values of the model's variables (SI units)
    Machine                      group mass, unbalance, machine mass, floor friction, motor
    SpinProfile                  the drum's commanded speed over time
    Windows                      the transient and steady windows the measures are taken over
    Metrics, compute_metrics     the paper's vibration measures, f1-f3 and the stepping check
    Trajectory                   one simulated run as arrays
    TwinError                    every error twin raises on purpose

model: MJCF ⇄ TwinModel (twin.model)
    TwinModel, load_model        a model file checked against the contract, its variables and statics
    default_model_path           the shipped paper model
    default_machine              the machine every command and function runs given none (rig on the paper's models)

sim: runs → trajectories (twin.sim)
    SimOptions                   integrator, step, gravity, engine, checks
    simulate                     designs × machines × profiles → trajectories, in one batched call

evaluation: runs → scored results, anywhere (twin.evaluation)
    evaluate                     designs × machines × profiles → metrics (twin.evaluation.backend: Dask)

measurement (twin.measurement): record, sensor, damage, reading, estimate, validate, signals; drive,
    drive_reading, torque_ripple, unbalance (the drive's signals and the unbalance from them)
studies (twin.studies): optimize, sweep, envelope, sensitivity, modes, calibrate, truth, inspection, fmu,
    policy and cycle (the spin cycle's controller)
recording (twin.recording): rerun recordings of every study; cli (twin.cli): the `twin` command

The names load on first use (`from twin import simulate` imports mujoco then), so that importing
twin, or its command line, stays fast.
"""

import importlib

_EXPORTS = {
    # core
    "Design": "twin.core.design", "PRESETS": "twin.core.design", "preset": "twin.core.design",
    "Machine": "twin.core.machine", "SpinProfile": "twin.core.profiles", "Windows": "twin.core.metrics",
    "Metrics": "twin.core.metrics", "compute_metrics": "twin.core.metrics", "Trajectory": "twin.core.trajectory",
    "TwinError": "twin.core.errors",
    # model
    "TwinModel": "twin.model.twin_model", "load_model": "twin.model.twin_model",
    "default_model_path": "twin.model.twin_model", "default_machine": "twin.model.twin_model",
    # sim
    "SimOptions": "twin.sim.simulation", "simulate": "twin.sim.simulation",
    # evaluation
    "evaluate": "twin.evaluation.local",
}

__all__ = list(_EXPORTS)


def __getattr__(name: str):
    if name in _EXPORTS:
        value = getattr(importlib.import_module(_EXPORTS[name]), name)
        globals()[name] = value
        return value
    raise AttributeError(f"module 'twin' has no attribute {name!r}")


def __dir__():
    return sorted(set(globals()) | set(_EXPORTS))
