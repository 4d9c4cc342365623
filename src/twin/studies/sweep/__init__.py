"""Design sweeps: the rows of a sweep (plan), its result files and the pick of the best (results), and the resumable run loop (run)."""

from twin.studies.sweep.plan import (DESIGN_FIELDS, FITNESS, MachineAxis, Plan, RESULT_KEYS, grid_plan, lhs_plan,
    load_sweep_space, paper_grid, read_designs_csv)
from twin.studies.sweep.results import SweepFiles, extra_metric_keys, read_results, result_columns, top
from twin.studies.sweep.run import SweepInterrupted, SweepResult, check_plan, run_sweep
