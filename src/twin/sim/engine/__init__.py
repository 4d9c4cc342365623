"""The local engine behind simulate and evaluate.

- trim: what a run needs of a model (sensors, geoms) and the batching constants;
- base: designs written into a compiled model of the run options (the design writer);
- worlds: many washers in one MjModel, with their index maps;
- run: which runs batch how (plan), and the pipelined rollout of chunks (stream, simulate).
"""

from twin.sim.engine.base import BASES, Base, base_for, differences
from twin.sim.engine.run import Chunk, Plan, chunks_of, plan, simulate, stream
from twin.sim.engine.trim import FULL, HUGE_STATE, IN_FLIGHT, MAX_CONTACT_WORLDS, WORLDS, metric_sensors, trim
from twin.sim.engine.worlds import ModelMismatch, Worlds

__all__ = ["BASES", "Base", "base_for", "Chunk", "FULL", "HUGE_STATE", "IN_FLIGHT", "MAX_CONTACT_WORLDS", "ModelMismatch", "Plan", "WORLDS",
           "Worlds", "chunks_of", "differences", "metric_sensors", "plan", "simulate", "stream", "trim"]
