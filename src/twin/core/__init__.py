"""The vocabulary every layer shares: designs, machines, spin profiles, design spaces, metrics,
statuses, errors and atomic file output. numpy (and scipy, imported when a Latin hypercube is drawn), no
MuJoCo, so it imports fast."""
