"""Runs → trajectories: run options, the spin control, rollouts (one model per design, or many
washers per MjModel in the engine), the forces on the cabinet and the checks that say whether a
run can be trusted."""
