"""twin: a MuJoCo digital twin of a horizontal-axis washing machine's suspension."""

from twin.design import Design, PRESETS, preset
from twin.errors import TwinError
from twin.machine import Machine
from twin.model import TwinModel, load_model, default_model_path
from twin.profiles import SpinProfile
from twin.simulation import SimOptions, Trajectory, simulate
from twin.metrics import Windows, Metrics, compute_metrics
from twin.evaluate import evaluate

__all__ = [
    "Design", "PRESETS", "preset", "TwinError", "Machine", "TwinModel", "load_model",
    "default_model_path", "SpinProfile", "SimOptions", "Trajectory", "simulate",
    "Windows", "Metrics", "compute_metrics", "evaluate",
]
