"""What users ask of the twin: optimisation, sweeps, the safe-speed envelope, sensitivity, modes,
calibration, and exhaustive truth for judging optimisers."""
