"""twin: a MuJoCo digital twin of a horizontal-axis washing machine's suspension.

The names below load on first use (`from twin import simulate` imports mujoco then), so that
importing twin, or its command line, stays fast.
"""

import importlib

from twin.evaluate import evaluate  # light; bound here so twin.evaluate is the function, as it always was

_EXPORTS = {
    "Design": "twin.design", "PRESETS": "twin.design", "preset": "twin.design", "TwinError": "twin.errors",
    "Machine": "twin.machine", "TwinModel": "twin.model", "load_model": "twin.model",
    "default_model_path": "twin.model", "SpinProfile": "twin.profiles", "SimOptions": "twin.simulation",
    "Trajectory": "twin.simulation", "simulate": "twin.simulation", "Windows": "twin.metrics",
    "Metrics": "twin.metrics", "compute_metrics": "twin.metrics",
}

__all__ = [*_EXPORTS, "evaluate"]


def __getattr__(name: str):
    if name in _EXPORTS:
        value = getattr(importlib.import_module(_EXPORTS[name]), name)
        globals()[name] = value
        return value
    raise AttributeError(f"module 'twin' has no attribute {name!r}")


def __dir__():
    return sorted(set(globals()) | set(_EXPORTS))
