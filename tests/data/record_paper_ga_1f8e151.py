"""Provenance of paper_ga_1f8e151.json: run once at commit 1f8e151 (before the GA had modes), when GASettings()
meant the paper GA (re-run today it would need GASettings(mode="paper", ...) and --mode paper). Not a test;
kept so the recorded values can be traced: the paper mode must reproduce them (tests/test_optimizer_methods.py)."""
import hashlib, json, subprocess, sys, tempfile
from pathlib import Path
ROOT = Path(__file__).resolve().parents[2]
sys.path.insert(0, str(ROOT / "tests"))
from test_optimize import Counting, smooth, SPACE
from twin.studies.optimize import GASettings, optimize
from twin.core.machine import Machine
from twin.cli import main

commit = subprocess.run(["git", "rev-parse", "HEAD"], capture_output=True, text=True, cwd=ROOT).stdout.strip()
out = {"commit": commit, "synthetic": [], "cli": []}
dead = lambda d: d.k > 6000
cases = [
    {"population": 10, "generations": 8, "seed": 3},
    {"population": 10, "generations": 8, "seed": 3, "stall_tolerance": 0.0},
    {"population": 12, "generations": 30, "seed": 7, "dead": True},
    {"population": 20, "generations": 15, "seed": 0},
    {"population": 8, "generations": 50, "seed": 1, "flat": True},
    {"population": 20, "generations": 15, "seed": 2, "stall_tolerance": 0.0, "dead": True},
    {"population": 10, "generations": 6, "seed": 4, "selection": "tournament", "elitism": 2, "crossover": "uniform"},
]
for case in cases:
    kw = {k: v for k, v in case.items() if k not in ("dead", "flat")}
    fn = (lambda d: 100.0) if case.get("flat") else smooth
    ev = Counting(fn, dead=dead if case.get("dead") else (lambda d: False))
    r = optimize(None, SPACE, GASettings(**kw), machine=Machine(), evaluator=ev)
    out["synthetic"].append({"case": case, "history": [g.as_dict() for g in r.history], "best_design": r.best_design.as_dict(),
                             "best_fitness": r.best_fitness, "termination": r.termination, "evaluations": r.evaluations,
                             "populations_sha256": hashlib.sha256(b"".join(rows.astype("<f8").tobytes() + fit.astype("<f8").tobytes() for rows, fit in r.populations)).hexdigest()})
with tempfile.TemporaryDirectory() as d:
    args = ["optimize", "--population", "6", "--generations", "2", "--seed", "5", "--quiet", "--duration", "6",
            "--transient", "0:3", "--steady", "4:6"]
    j = Path(d) / "r.json"
    assert main([*args, "--json", str(j)]) == 0
    r = json.loads(j.read_text())
    out["cli"].append({"argv": args, "result": {k: r[k] for k in ("best", "history", "termination", "evaluations", "settings")}})
(ROOT / "tests" / "data" / "paper_ga_1f8e151.json").write_text(json.dumps(out, indent=1) + "\n")
print("ok", [s["termination"] for s in out["synthetic"]], out["cli"][0]["result"]["termination"])
