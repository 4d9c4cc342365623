"""The published numbers that are cheap to compute, computed again and compared with the pages that quote them.

    .venv/bin/python scripts/docs_numbers.py            # print each number: the page's and today's
    .venv/bin/python scripts/docs_numbers.py --check    # exit 1 if any page differs
    .venv/bin/python scripts/docs_numbers.py --write    # write today's numbers into the pages

Each claim is a number in a page between two fixed pieces of text, and the command (or API call)
that gives it: the README tour's outputs, the test count, the command defaults, the machines'
masses and modes, example outputs in docs/usage.md and docs/measurement.md. tests/test_docs_numbers.py
checks the quick ones on every run of the suite (and the test count on a run of the whole suite),
so a change that moves a number fails until its page moves with it; `--write` moves them.
Times are not claims here: a page gives a time with the machine and date it was measured on.
Studies (accuracy, calibration, optimiser benchmark, ...) are published by their own scripts.
"""

from __future__ import annotations

import argparse
import contextlib
import dataclasses
import functools
import io
import re
import subprocess
import sys
import tempfile
from collections.abc import Callable
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]


@dataclasses.dataclass(frozen=True)
class Claim:
    """A number of a page: the text between `before` and `after` (every place it occurs), and how
    to compute it. `quick`: cheap enough for the test suite (a few seconds at most)."""

    name: str
    page: str
    before: str
    after: str
    compute: Callable[[], str]
    quick: bool = True

    @property
    def pattern(self) -> re.Pattern:
        return re.compile(re.escape(self.before) + r"(.+?)" + re.escape(self.after))

    def quoted(self, root: Path = ROOT) -> list[str]:
        """The values the page gives (one per place)."""
        return self.pattern.findall((root / self.page).read_text(encoding="utf-8"))

    def write(self, value: str, root: Path = ROOT) -> bool:
        path = root / self.page
        text = path.read_text(encoding="utf-8")
        new = self.pattern.sub(lambda m: self.before + value + self.after, text)
        if new != text:
            path.write_text(new, encoding="utf-8")
        return new != text


def _cli(*argv: str) -> str:
    """stdout of `twin ARGV` run in this process (stderr dropped), failing loudly on an error status."""
    from twin.cli import main

    out, err = io.StringIO(), io.StringIO()
    with contextlib.redirect_stdout(out), contextlib.redirect_stderr(err):
        rc = main(list(argv))
    if rc != 0:
        raise RuntimeError(f"twin {' '.join(argv)} exited {rc}: {err.getvalue().strip()[-300:]}")
    return out.getvalue()


def _find(pattern: str, text: str, what: str) -> str:
    m = re.search(pattern, text)
    if not m:
        raise RuntimeError(f"{what}: no match for {pattern!r} in the output")
    return m.group(1)


# -- what the numbers are ----------------------------------------------------------------------------------------
def tour_optimize_designs() -> str:
    out = _cli("optimize", "--fitness", "f3", "--population", "20", "--generations", "10", "--quiet")
    return _find(r"; (\d+) designs simulated", out, "twin optimize")


def sidemotor_optimize_designs() -> str:
    out = _cli("optimize", "--model", "washer2d_sidemotor", "--population", "10", "--generations", "4", "--quiet")
    return _find(r"; (\d+) designs simulated", out, "twin optimize --model washer2d_sidemotor")


def default(command: str, option: str) -> Callable[[], str]:
    def compute() -> str:
        from twin.cli import build_parser

        return f"{getattr(build_parser().parse_args([command]), option):g}"
    return compute


def envelope_grid(which: str) -> Callable[[], str]:
    def compute() -> str:
        from twin.studies import envelope

        return str(len(envelope.DEFAULT_MASSES_KG if which == "masses" else envelope.DEFAULT_RPMS))
    return compute


@functools.cache
def modes(machine: str) -> Callable[[], str]:
    """The paper design's two natural frequencies on a machine, "x.xx / y.yy Hz"."""
    @functools.cache  # two pages quote the model machine's
    def compute() -> str:
        out = _cli("modes", "--design", "paper", "--machine", machine)
        f = [float(v) for v in re.findall(r"^\s+\d \([xz]\)\s+([\d.]+)", out, re.M)]
        if len(f) != 2:
            raise RuntimeError(f"twin modes --machine {machine}: expected two modes, got {f}")
        return f"{f[0]:.2f} / {f[1]:.2f} Hz"
    return compute


def machine_values(machine: str) -> Callable[[], str]:
    """A machine's group and whole mass and its unbalance, as the table gives them."""
    def compute() -> str:
        from twin.cli.common import default_machine
        from twin.model.twin_model import load_model

        twin = load_model()
        m = default_machine(twin, None if machine == "rig" else machine)
        return (f"{m.group_mass_kg:.1f} kg group of {m.machine_mass_kg:.1f} kg, unbalance {m.unbalance_mass_kg:.3f} kg "
                f"at {m.unbalance_radius_m:.2f} m")
    return compute


@functools.cache
def _simulated(machine: str | None) -> dict[str, float]:
    """The original design's measures from `twin simulate` (on its default machine, or --machine)."""
    out = _cli("simulate", *(("--machine", machine) if machine else ()))
    return {k: float(_find(rf"(?m)^\s+{re.escape(label)}\s+(-?[\d.]+)", out, "twin simulate"))
            for k, label in (("f3", "f3 (1/m)"), ("margin", "stepping margin (N)"))}


def simulated(machine: str | None, key: str) -> Callable[[], str]:
    return lambda: f"{_simulated(machine)[key]:.2f}"


def robust_example_feasible() -> str:
    grid = ('[unbalance_angle_rad]\nlow = 0.0\nhigh = 5.497787143782138\nn = 8\n'
            '[unbalance_mass_kg]\nlevels = [0.5, 0.712, 1.0]\n')
    with tempfile.TemporaryDirectory() as d:
        path = Path(d) / "robust.toml"
        path.write_text(grid)
        out = _cli("sweep", "--grid", str(path), "--design", "paper-f3", "--top", "3", "--no-progress")
    return _find(r"designs: [^;]*?(\d+) feasible", out, "twin sweep --grid robust.toml")


def test_count() -> str:
    """The tests the suite collects (pytest --collect-only, in a fresh process)."""
    out = subprocess.run([sys.executable, "-m", "pytest", "--collect-only", "-q", "-p", "no:cacheprovider"],
                         cwd=ROOT, capture_output=True, text=True).stdout
    return _find(r"(\d+) tests? collected", out, "pytest --collect-only")


CLAIMS = (
    Claim("tests", "README.md", "`.ci/run` collects ", " tests", test_count, quick=False),
    Claim("tour optimize", "README.md", "a short GA run (", " designs", tour_optimize_designs),
    Claim("population default", "README.md", "the defaults are population ", " and", default("optimize", "population")),
    Claim("generations default", "README.md", "and up to ", " generations)", default("optimize", "generations")),
    Claim("envelope masses", "README.md", "excursion over ", " unbalances", envelope_grid("masses")),
    Claim("envelope speeds", "README.md", "unbalances × ", " top speeds", envelope_grid("rpms")),
    Claim("sidemotor optimize", "README.md", "--export recordings/sm_best.xml   # ", " designs",
          sidemotor_optimize_designs, quick=False),
    *(Claim(f"machine {m}", "README.md", f"| `{m}` | ", " |", machine_values(m)) for m in ("rig", "paper-sim", "model")),
    *(Claim(f"modes {m}", "README.md", f"`twin modes --machine {m}`: ", ")", modes(m)) for m in ("rig", "paper-sim", "model")),
    Claim("modes model (measurement)", "docs/measurement.md", "the paper design's modes on the model machine are ",
          " (`twin modes", modes("model")),
    Claim("robust example", "docs/usage.md", "# 24 designs: 24 ok, ", " feasible", robust_example_feasible),
    Claim("api default before", "docs/usage.md", "original design's f3 ", " (now", simulated("model", "f3")),
    Claim("api default now", "docs/usage.md", "(now ", ") and stepping", simulated(None, "f3")),
    Claim("api default before (margin)", "docs/usage.md", ") and stepping margin ", " N (now", simulated("model", "margin")),
    Claim("api default now (margin)", "docs/usage.md", " N (now ", " N)", simulated(None, "margin")),
)


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    mode = ap.add_mutually_exclusive_group()
    mode.add_argument("--check", action="store_true", help="exit 1 if a page quotes another number")
    mode.add_argument("--write", action="store_true", help="write today's numbers into the pages")
    ap.add_argument("--quick", action="store_true", help="only the claims the test suite computes")
    args = ap.parse_args()
    bad = 0
    for claim in CLAIMS:
        if args.quick and not claim.quick:
            continue
        value, quoted = claim.compute(), claim.quoted()
        ok = bool(quoted) and all(q == value for q in quoted)
        if args.write and not ok and quoted:
            claim.write(value)
        state = "ok" if ok else ("written" if args.write and quoted else "DIFFERS")
        if not quoted:
            state = "NOT FOUND"
        bad += state in ("DIFFERS", "NOT FOUND")
        print(f"{state:<9} {claim.page:<22} {claim.name:<26} page {', '.join(quoted) or '-':<34} now {value}",
              flush=True)
    return 1 if bad and (args.check or args.write) else 0


if __name__ == "__main__":
    sys.exit(main())
