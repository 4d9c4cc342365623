"""The vocabulary every layer shares: designs, machines, spin profiles, design spaces, metrics,
statuses, errors and atomic file output. numpy only (no MuJoCo), so it imports fast."""
