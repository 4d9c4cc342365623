"""Design optimisation: its settings (GA, the paper's GA, NSGA-II, differential evolution), the results a run gives, the run itself on one batched evaluation per generation, and its checkpoints."""

from twin.studies.optimize.checkpoint import CHECKPOINT_VERSION, Checkpoint, load_checkpoint, write_checkpoint
from twin.studies.optimize.results import GAResult, Generation, Interrupted, pareto_mask
from twin.studies.optimize.run import optimize
from twin.studies.optimize.settings import (CROSSOVERS, DE_KNOBS, DE_STRATEGIES, DEFAULT_DE, DEFAULT_GA,
    DEFAULT_SEARCH, DEFAULT_STOP, FITNESS, GA_KNOBS, GASettings, METHODS, MODES, MUTATIONS, OBJECTIVES, PAPER_GA,
    PAPER_STOP, SEARCH_KNOBS, SELECTIONS)
