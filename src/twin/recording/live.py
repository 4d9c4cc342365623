"""Live views: a long run streamed into a rerun viewer as it computes, one generation or chunk at a time.

`open_live(kind, target, **settings)` starts a helper process that owns the stream (an explicit
recording stream with one gRPC sink) and returns a `Live` whose `send(method, *args)` hands it
each step (a method of the kind's class and its arguments). The target is a viewer it spawns
("spawn": `rerun` on rerun's default port, or the one already listening there) or one listening
at an address (`rerun+http://127.0.0.1:9876/proxy`). Nothing here may stop or slow the run:
`send` only queues (a full queue drops the step and counts it), the helper connects, retries (a
viewer started later is connected to then) and logs on its own, and `close` waits at most
`FLUSH_S` to hand it the last steps, then leaves it to finish by itself. The run's .rrd is
written by the recording functions as before. Kinds: "optimisation" (`LiveOptimisation`),
"sweep" (`LiveSweep`), "envelope" (`LiveEnvelope`), "calibration" (`LiveCalibration`).
"""

from __future__ import annotations

import contextlib
import json
import os
import queue
import subprocess
import sys
import threading
import urllib.parse
import uuid
from collections.abc import Callable
from pathlib import Path

import numpy as np
import rerun as rr
import rerun.blueprint as rrb

from twin.core.errors import InputError

SPAWN = "spawn"
FLUSH_S = 1.0  # the longest a finished run waits for its live view to hand what is queued to the viewer
QUEUE = 256  # steps queued for the helper before new ones are dropped
DEFAULT_URL = "rerun+http://127.0.0.1:9876/proxy"


def check_target(target: str | None) -> str | None:
    """None (no live view), "spawn", or a rerun gRPC address (rerun+http[s]://HOST:PORT/proxy)."""
    if target is None or target == SPAWN:
        return target
    if not (target.startswith(("rerun+http://", "rerun+https://", "rerun://")) and target.rstrip("/").endswith("/proxy")):
        raise InputError(f"--live takes no value (spawn a viewer) or a viewer's address like {DEFAULT_URL}, "
                         f"got {target!r}")
    address = urllib.parse.urlsplit(target.split("+", 1)[-1])
    try:
        port = address.port
    except ValueError:  # not a number, or outside 0-65535
        port = -1
    if not address.hostname or port is not None and not 1 <= port <= 65535:
        raise InputError(f"--live {target!r}: a viewer's address needs a host and a port from 1 to 65535, "
                         f"like {DEFAULT_URL}")
    return target


class LiveView:
    """One live stream into a viewer. `log(fn)` runs fn(rec) and never raises; `close()` ends it."""

    def __init__(self, target: str, name: str, blueprint: rrb.Blueprint, application_id: str = "twin"):
        self.target = check_target(target)
        self.rec = None
        self.failed: str | None = None
        try:
            rec = rr.RecordingStream(application_id, recording_id=uuid.uuid4())
            if self.target == SPAWN:
                rec.spawn(connect=True, hide_welcome_screen=True)
            else:
                rec.connect_grpc(self.target)
            rec.send_blueprint(blueprint, make_active=True)  # this run's layout, whatever the viewer showed
            rec.send_recording_name(f"live: {name}")
            self.rec = rec
        except Exception as e:  # noqa: BLE001 - a viewer that cannot be reached never stops the run
            self._off(e)

    def _off(self, error: BaseException) -> None:
        if self.failed is None:
            self.failed = " ".join(str(error).split()) or type(error).__name__
            print(f"twin: live view off ({self.failed}); the run goes on", file=sys.stderr)
        self.rec = None

    def log(self, fn: Callable[[rr.RecordingStream], None]) -> None:
        if self.rec is None:
            return
        try:
            fn(self.rec)
        except Exception as e:  # noqa: BLE001
            self._off(e)

    def close(self) -> None:
        rec, self.rec = self.rec, None
        if rec is None:
            return
        try:
            rec.flush(timeout_sec=FLUSH_S)
        except Exception:  # noqa: BLE001 - no viewer took it: what is queued is dropped
            pass
        try:
            rec.disconnect()
        except Exception:  # noqa: BLE001
            pass

    def __enter__(self):
        return self

    def __exit__(self, *exc):
        self.close()
        return False


def _blueprint(layout, timeline: str) -> rrb.Blueprint:
    """A live layout: the time panel on the run's timeline, open (it follows the newest data)."""
    return rrb.Blueprint(layout, rrb.TimePanel(timeline=timeline), rrb.BlueprintPanel(state="collapsed"),
                         rrb.SelectionPanel(state="collapsed"))


class LiveOptimisation:
    """An optimisation as it runs: the history's charts, the best genes and the population planes,
    one generation at a time, on the `generation` timeline (the layout of its recording). The
    planes span the design space's bounds; colours follow the fitness range seen so far."""

    def __init__(self, target: str, genes, units, lower, upper, label: str = "optimisation"):
        from twin.recording.files import GEN_TIMELINE
        from twin.recording.optimization import optimisation_tabs

        self.genes, self.units = tuple(genes), units
        self.lo, self.hi = np.asarray(lower, float), np.asarray(upper, float)
        self.fit = None
        tabs = optimisation_tabs(self.genes, units, population=bool(self.genes), pareto=False)
        self.view = LiveView(target, label, _blueprint(rrb.Tabs(*tabs), GEN_TIMELINE))

    def generation(self, row: dict, designs: np.ndarray, fitness: np.ndarray) -> None:
        """One generation: its history row (`record_optimization`'s keys) and population (n, genes)."""
        from twin.recording.optimization import log_population, fitness_range, log_history

        f = np.asarray(fitness, float)
        lo, hi = fitness_range(f)
        self.fit = (lo, hi) if self.fit is None else (min(self.fit[0], lo), max(self.fit[1], hi))
        gen = np.array([int(row["generation"])])

        def send(rec):
            log_history(rec, [row], self.genes, self.units)
            if self.genes:
                log_population(rec, gen, self.genes, [np.asarray(designs, float)], [f], self.lo, self.hi,
                                *self.fit, self.units)

        self.view.log(send)

    def close(self) -> None:
        self.view.close()


SWEEP_TIMELINE = "designs"  # how many designs a sweep had finished


class LiveSweep:
    """A sweep as it runs: every finished design in the planes of its design space (all so far
    shown, coloured by fitness), and the count, feasible count and best fitness so far, chunk by
    chunk on the `designs` timeline."""

    def __init__(self, target: str, genes, units, lower, upper, fitness: str, label: str = "sweep"):
        from twin.recording.optimization import PLANE_BOUNDS, plane_name, gene_planes

        self.genes, self.units, self.key = tuple(genes), units, fitness
        self.lo, self.hi = np.asarray(lower, float), np.asarray(upper, float)
        self.done, self.feasible, self.best, self.fit = 0, 0, 0.0, None
        upto = rr.VisibleTimeRange(SWEEP_TIMELINE, start=rr.TimeRangeBoundary.infinite(),
                                   end=rr.TimeRangeBoundary.cursor_relative())
        planes = [rrb.Spatial2DView(origin=f"/design_space/{plane_name(self.genes, p)}",
                                    name=f"Designs so far: {self.genes[p[1]]} vs {self.genes[p[0]]}",
                                    visual_bounds=PLANE_BOUNDS, time_ranges=upto)
                  for p in gene_planes(len(self.genes))] if len(self.genes) > 1 else []
        layout = rrb.Horizontal(rrb.Vertical(rrb.TimeSeriesView(origin="/progress/count", name="Designs: done, feasible"),
                                             rrb.TimeSeriesView(origin="/progress/best", name=f"Best {fitness} so far")),
                                *([rrb.Grid(*planes)] if planes else []), column_shares=[1, 2])
        self.view = LiveView(target, label, _blueprint(layout, SWEEP_TIMELINE))
        self.view.log(lambda rec: (
            rec.log("progress/count", rr.SeriesLines(names=["done", "feasible"], colors=[(90, 90, 90), (0, 150, 90)]),
                    static=True),
            rec.log("progress/best", rr.SeriesLines(names=[f"best {fitness}"], colors=[(220, 60, 40)]), static=True)))

    def chunk(self, designs: np.ndarray, fitness: np.ndarray, feasible: np.ndarray) -> None:
        """One finished chunk: its designs (n, genes), their fitness (0: dead or stepping) and which
        are feasible (twin.core.metrics.feasible, as the sweep counts them)."""
        from twin.recording.optimization import log_population, fitness_range

        f = np.asarray(fitness, float)
        self.done += len(f)
        alive = np.asarray(feasible, bool)
        self.feasible += int(alive.sum())
        self.best = max(self.best, float(f[alive].max()) if alive.any() else 0.0)
        lo, hi = fitness_range(f)
        self.fit = (lo, hi) if self.fit is None else (min(self.fit[0], lo), max(self.fit[1], hi))

        def send(rec):
            rec.set_time(SWEEP_TIMELINE, sequence=self.done)
            rec.log("progress/count", rr.Scalars([self.done, self.feasible]))
            rec.log("progress/best", rr.Scalars(self.best))
            if len(self.genes) > 1:
                log_population(rec, np.array([self.done]), self.genes, [np.asarray(designs, float)], [f],
                                self.lo, self.hi, *self.fit, self.units, timeline=SWEEP_TIMELINE)

        self.view.log(send)

    def close(self) -> None:
        self.view.close()


class LiveEnvelope:
    """A safe-speed envelope as it runs: its charts and heat map redrawn as each chunk of cells
    finishes (cells not yet run are light grey)."""

    def __init__(self, target: str, masses, rpms, clearance_mm: float, label: str = "safe-speed envelope"):
        from twin.recording.envelope import ENVELOPE_TIMELINE, envelope_layout

        self.masses, self.rpms = np.asarray(masses, float), np.asarray(rpms, float)
        shape = (len(self.masses), len(self.rpms))
        self.margin, self.excursion = np.full(shape, np.nan), np.full(shape, np.nan)
        self.safe = np.ones(shape, bool)
        self.clearance_mm = float(clearance_mm)
        self.view = LiveView(target, label, _blueprint(envelope_layout(), ENVELOPE_TIMELINE))

    @staticmethod
    def values(cells, clearance_mm: float) -> tuple[list[float], list[float], list[bool]]:
        """What `chunk` draws of a chunk's cells (each a Metrics): margins (N), excursions (mm), safe."""
        from twin.studies.envelope import excursion_mm, problems

        return ([float(m.stepping_margin_N) for m in cells], [float(excursion_mm(m)) for m in cells],
                [not problems(m, clearance_mm) for m in cells])

    def chunk(self, start: int, margins, excursions, safe) -> None:
        """Cells start, start+1, ... (mass-major, as twin.studies.envelope runs them): their stepping
        margins (N), tub excursions (mm) and whether each is safe (`values`)."""
        from twin.recording.envelope import log_envelope

        n = len(self.rpms)
        for k, (margin, excursion, ok) in enumerate(zip(margins, excursions, safe)):
            i, j = divmod(int(start) + k, n)
            self.margin[i, j], self.excursion[i, j], self.safe[i, j] = float(margin), float(excursion), bool(ok)
        self.view.log(lambda rec: log_envelope(rec, self.masses, self.rpms, self.margin, self.excursion, self.safe,
                                               self.clearance_mm))

    def close(self) -> None:
        self.view.close()


CAL_TIMELINE = "round"  # a calibration's batched rounds of simulations


class LiveCalibration:
    """A calibration as it runs: per round, the best cost (sum of squared relative residuals) of
    the round's batch and the parameters of that point, on the `round` timeline."""

    def __init__(self, target: str, label: str = "calibration"):
        self.round, self.best = 0, np.inf
        layout = rrb.Horizontal(rrb.Vertical(rrb.TimeSeriesView(origin="/cost", name="Cost: best of the round, best so far"),
                                             rrb.TimeSeriesView(origin="/residuals", name="Relative residuals of the best so far")),
                                rrb.TimeSeriesView(origin="/parameters", name="Parameters of the best so far"))
        self.view = LiveView(target, label, _blueprint(layout, CAL_TIMELINE))

    def batch(self, names, points: np.ndarray, residuals: np.ndarray, keys=()) -> None:
        points, residuals = np.asarray(points, float), np.asarray(residuals, float)
        cost = np.sum(residuals ** 2, axis=1)
        i = int(np.argmin(cost))
        improved = cost[i] < self.best
        self.best = min(self.best, float(cost[i]))
        self.round += 1

        def send(rec):
            rec.set_time(CAL_TIMELINE, sequence=self.round)
            rec.log("cost/round", rr.Scalars(float(cost[i])))
            rec.log("cost/best", rr.Scalars(self.best))
            if improved:
                for n, v in zip(names, points[i]):
                    rec.log(f"parameters/{rr.escape_entity_path_part(n)}", rr.Scalars(float(v)))
                for k, r in zip(keys or range(residuals.shape[1]), residuals[i]):
                    rec.log(f"residuals/{rr.escape_entity_path_part(str(k))}", rr.Scalars(float(r)))

        self.view.log(send)

    def close(self) -> None:
        self.view.close()


KINDS = {"optimisation": LiveOptimisation, "sweep": LiveSweep, "envelope": LiveEnvelope,
         "calibration": LiveCalibration}
STEPS = {"optimisation": ("generation",), "sweep": ("chunk",), "envelope": ("chunk",), "calibration": ("batch",)}
MAX_FRAME = 1 << 28  # bytes: far above any step a run sends


class BadStep(ValueError):
    """A frame on the helper's input that is not a step the run sends (the helper stops, exit 2)."""


def _plain(obj):
    """What json cannot write itself: numpy arrays as (nested) lists, numpy numbers as Python ones."""
    if isinstance(obj, np.ndarray):
        return obj.tolist()
    if isinstance(obj, np.generic):
        return obj.item()
    raise TypeError(f"a live step carries a {type(obj).__name__}, not data")


def encode(item) -> bytes:
    """One frame: an 8-byte little-endian length, then the item as JSON (NaN and infinities as
    JSON's extension writes them; arrays as lists). Data only: the helper never runs what it reads."""
    body = json.dumps(item, default=_plain, separators=(",", ":")).encode()
    return len(body).to_bytes(8, "little") + body


def _frames(stream):
    """The JSON items on the helper's input, until end of stream; BadStep for anything else."""
    while len(head := stream.read(8)) == 8:
        size = int.from_bytes(head, "little")
        if size > MAX_FRAME:
            raise BadStep(f"a frame of {size} bytes (at most {MAX_FRAME})")
        body = stream.read(size)
        if len(body) != size:
            raise BadStep(f"a frame cut short ({len(body)} of {size} bytes)")
        try:
            item = json.loads(body)
        except ValueError:  # UnicodeDecodeError included
            raise BadStep("a frame that is not JSON") from None
        yield item
    if head:
        raise BadStep(f"a frame header cut short ({len(head)} of 8 bytes)")


def _steps(kind: str, frames):
    """(method, args) of each step after the settings: a method the kind's class takes, with a list of arguments."""
    for item in frames:
        if not (isinstance(item, list) and len(item) == 2 and item[0] in STEPS[kind] and isinstance(item[1], list)):
            raise BadStep(f"a step that is not one of {', '.join(STEPS[kind])} with its arguments: "
                          f"{str(item)[:80]}")
        yield item[0], item[1]


def _serve(kind: str, target: str) -> int:
    """The helper process: its settings, then every step, from stdin until the run closes it. The
    input is data (JSON frames, see encode); anything else stops the helper with one line, status 2."""
    if kind not in KINDS:
        print(f"twin live view: unknown kind {kind!r}; expected one of {', '.join(KINDS)}", file=sys.stderr)
        return 2
    frames = _frames(sys.stdin.buffer)
    view = None
    try:
        settings = next(frames, None)
        if settings is None:
            return 0
        if not isinstance(settings, dict):
            raise BadStep("settings that are not a JSON object")
        try:
            view = KINDS[kind](target, **settings)
        except TypeError as e:
            raise BadStep(f"settings the {kind} view does not take ({e})") from None
        for method, args in _steps(kind, frames):
            try:
                getattr(view, method)(*args)
            except (TypeError, ValueError, IndexError, KeyError) as e:
                raise BadStep(f"a {method} step with arguments it does not take ({' '.join(str(e).split())})") from None
    except BadStep as e:
        print(f"twin live view: malformed input: {e}; the live view stops", file=sys.stderr)
        return 2
    except (KeyboardInterrupt, OSError):
        pass
    finally:
        if view is not None:
            view.close()
    return 0


class Live:
    """The run's side of a live view: `send` queues a step for the helper process and never waits.

    The helper is its own process (its own session: a run that ends, or is interrupted, does not
    take it along before it has passed on what it holds); a thread of the run writes the queued
    steps to its stdin. `close` hands it the rest, waiting at most FLUSH_S, and leaves it to finish
    (at most the SDK's own timeouts, a few seconds where no viewer ever answered)."""

    def __init__(self, kind: str, target: str, settings: dict):
        if kind not in KINDS:
            raise InputError(f"unknown live view {kind!r}; expected one of {', '.join(KINDS)}")
        self.kind, self.target = kind, check_target(target)
        self.dropped = 0
        src = str(Path(__file__).resolve().parents[2])  # the helper imports this twin, whatever the path
        env = {**os.environ, "RUST_LOG": "off",  # the SDK's own lines (no viewer yet, retries) stay out
               "PYTHONPATH": os.pathsep.join([src, *filter(None, [os.environ.get("PYTHONPATH")])])}
        self.process = subprocess.Popen([sys.executable, "-m", "twin.recording.live", kind, self.target],
                                        stdin=subprocess.PIPE, stdout=subprocess.DEVNULL, env=env,
                                        start_new_session=True)
        self.steps: queue.Queue = queue.Queue(QUEUE)
        self.steps.put(settings)
        self.writer = threading.Thread(target=self._write, name=f"twin live {kind}", daemon=True)
        self.writer.start()

    def _write(self) -> None:
        pipe = self.process.stdin
        try:
            while (item := self.steps.get()) is not None:
                pipe.write(encode(item))
                pipe.flush()
        except (OSError, ValueError, TypeError):  # the helper is gone (or a step is not data): the run goes on
            pass
        finally:
            with contextlib.suppress(OSError, ValueError):
                pipe.close()

    def send(self, method: str, *args) -> None:
        """Queue one step (a method of the kind's class and its arguments); a full queue drops it."""
        try:
            self.steps.put_nowait([method, list(args)])
        except queue.Full:
            self.dropped += 1

    def close(self) -> None:
        if self.writer is None:
            return
        try:
            self.steps.put(None, timeout=FLUSH_S)
        except queue.Full:
            self.dropped += 1
        self.writer.join(FLUSH_S)
        self.writer = None
        if self.dropped:
            print(f"twin: the live view fell behind and skipped {self.dropped} step(s); the run's files hold "
                  "everything", file=sys.stderr)

    def __enter__(self):
        return self

    def __exit__(self, *exc):
        self.close()
        return False


def open_live(kind: str, target: str | None, **settings) -> Live | None:
    """A live view of `kind` at `target` (None: no view); settings go to the kind's class."""
    return None if target is None else Live(kind, target, settings)


if __name__ == "__main__":
    sys.exit(_serve(sys.argv[1], sys.argv[2]))
