"""Live views: a long run streamed into a rerun viewer as it computes, one generation or chunk at a time.

`open_live(kind, target, **settings)` first finds the viewer (`find_viewer`): with "spawn", the
one listening on rerun's default port, else one it starts there, or none where none can start
(no display); with an address (`rerun+http://127.0.0.1:9876/proxy`), the viewer listening there
(or one that comes up there later). `Live.viewer` says which, in words the command prints. With a
viewer, a helper process owns the stream (an explicit recording stream with one gRPC sink) and
`Live.send(method, *args)` hands it each step (a method of the kind's class and its arguments).
Nothing here may stop or slow the run: `send` only queues (a full queue drops the step and
counts it), the helper connects, retries and logs on its own, and `close` gives it at most
`CLOSE_S` to pass on the last steps (of which at most `DRAIN_S` waiting on the viewer), then ends
it: no helper outlives its run. The run's .rrd is
written by the recording functions as before, with the same layout the live view shows. Kinds:
"optimisation" (`LiveOptimisation`), "sweep" (`LiveSweep`), "envelope" (`LiveEnvelope`),
"calibration" (`LiveCalibration`).
"""

from __future__ import annotations

import contextlib
import dataclasses
import json
import os
import queue
import re
import signal
import socket
import subprocess
import sys
import tempfile
import threading
import time
import urllib.parse
import uuid
from collections.abc import Callable
from pathlib import Path

import numpy as np
import rerun as rr
import rerun.blueprint as rrb

from twin.core.errors import InputError
from twin.recording.files import APP_ID, GEN_TIMELINE, SIM_TIMELINE, SWEEP_TIMELINE, stored_blueprint
from twin.recording.palette import HIDDEN_LEGEND
from twin.recording.scene import eye_controls

SPAWN = "spawn"
SPAWN_PORT = 9876  # rerun's default port: where --live alone looks for a viewer, and starts one
FLUSH_S = 0.5  # the longest the helper waits, after its last step, for a viewer that is not listening
DRAIN_S = 4.0  # ... and for one that listens to take what it sent (inside CLOSE_S: the run never waits longer)
CLOSE_S = 5.0  # the longest a finished run waits for its helper to pass on its last steps; then it is ended
START_S = 10.0  # a run that ends before its helper has started (seconds) waits for that, at most this long
SPAWN_WAIT_S = 10.0  # the longest a viewer started by --live gets to listen on its port
SPAWN_GRACE_S = 0.5  # ... and to keep running once it listens (one without a display listens, then exits)
QUEUE = 256  # steps queued for the helper before new ones are dropped


def url_for(port: int) -> str:
    """The gRPC address of a viewer listening on this machine's `port`."""
    return f"rerun+http://127.0.0.1:{port}/proxy"


DEFAULT_URL = url_for(SPAWN_PORT)


def check_target(target: str | None) -> str | None:
    """None (no live view), "spawn", or a rerun gRPC address (rerun+http[s]://HOST:PORT/proxy)."""
    if target is None or target == SPAWN:
        return target
    if not (target.startswith(("rerun+http://", "rerun+https://", "rerun://")) and target.rstrip("/").endswith("/proxy")):
        raise InputError(f"--live takes no value (spawn a viewer) or a viewer's address like {DEFAULT_URL}, "
                         f"got {target!r}")
    parts = urllib.parse.urlsplit(target.split("+", 1)[-1])
    try:
        port = parts.port
    except ValueError:  # not a number, or outside 0-65535
        port = -1
    if not parts.hostname or port is not None and not 1 <= port <= 65535:
        raise InputError(f"--live {target!r}: a viewer's address needs a host and a port from 1 to 65535, "
                         f"like {DEFAULT_URL}")
    return target


def address(url: str) -> tuple[str, int]:
    """(host, port) of a rerun gRPC address."""
    parts = urllib.parse.urlsplit(url.replace("rerun+", "", 1))
    secure = parts.scheme == "https"
    return parts.hostname or "127.0.0.1", parts.port or (443 if secure else 80)


def listening(host: str, port: int, timeout_s: float = 0.5) -> bool:
    """Whether something accepts connections there (a viewer's gRPC server, if it is rerun's port)."""
    try:
        with socket.create_connection((host, port), timeout=timeout_s):
            return True
    except OSError:
        return False


def no_display() -> str | None:
    """Why no native viewer can open a window here (None: it may): on Linux and the BSDs, neither
    an X nor a Wayland display named (what the viewer's windowing library needs)."""
    if sys.platform.startswith(("linux", "freebsd", "openbsd", "netbsd")) and not any(
            os.environ.get(k) for k in ("DISPLAY", "WAYLAND_DISPLAY", "WAYLAND_SOCKET")):
        return "no display: DISPLAY and WAYLAND_DISPLAY are unset"
    return None


def viewer_command(port: int) -> list[str]:
    """The rerun viewer beside this Python (rerun-sdk's), listening on `port`, as `rr.spawn` starts it."""
    exe = Path(sys.executable).with_name("rerun")
    base = [str(exe)] if exe.is_file() else [sys.executable, "-m", "rerun"]
    return [*base, "--port", str(port), "--memory-limit", "75%", "--hide-welcome-screen", "--expect-data-soon"]


def _last_error(log) -> str:
    """The line a viewer that exited left last on stderr, its error first (colour codes stripped)."""
    log.seek(0)
    lines = [re.sub(r"\x1b\[[0-9;]*m", "", ln).strip() for ln in log.read().decode("utf-8", "replace").splitlines()]
    lines = [ln for ln in lines if ln]
    err = [ln for ln in lines if ln.lower().startswith("error")] or lines[-1:]
    return (err[-1] if err else "no message")[:200]


def spawn_viewer(port: int, command: list[str] | None = None, wait_s: float = SPAWN_WAIT_S) -> tuple[int | None, str]:
    """Start a viewer listening on `port` (`command`: default `viewer_command(port)`), detached: it
    stays open after the run. (pid, "") once it listens and keeps running, or while it is still
    starting after `wait_s`; (None, why) when it exits first."""
    with tempfile.TemporaryFile() as log:
        try:
            proc = subprocess.Popen(command or viewer_command(port), stdin=subprocess.DEVNULL,
                                    stdout=subprocess.DEVNULL, stderr=log, start_new_session=True,
                                    env={**os.environ, "RERUN_APP_ONLY": "true"})
        except OSError as e:
            return None, f"the viewer did not start: {e.strerror or e}"
        t0, up = time.monotonic(), None
        while time.monotonic() - t0 < wait_s:
            if proc.poll() is not None:
                return None, f"the viewer exited with status {proc.returncode}: {_last_error(log)}"
            if up is None and listening("127.0.0.1", port, 0.2):
                up = time.monotonic()
            if up is not None and time.monotonic() - up >= SPAWN_GRACE_S:
                break
            time.sleep(0.05)
        return proc.pid, ""


@dataclasses.dataclass(frozen=True)
class Viewer:
    """Where a live view goes. state: "found" (a viewer listens at url), "spawned" (one was started
    there: detail names it), "awaited" (nothing listens at url yet; steps go there once something
    does) or "none" (no viewer could start, detail says why; url None: there is no live view)."""

    url: str | None
    state: str
    detail: str = ""

    def line(self) -> str:
        """What the command says about it (the run's own outputs are the command's to add)."""
        if self.state == "found":
            return f"live view: each step streams to the viewer found at {self.url} as it is computed"
        if self.state == "spawned":
            return f"live view: started a rerun viewer ({self.detail}); each step streams to it as it is computed"
        if self.state == "awaited":
            return f"live view: no viewer listens at {self.url} yet; each step streams there once one does"
        return f"live view: no viewer could start ({self.detail})"


def find_viewer(target: str) -> Viewer:
    """The viewer a live view streams to: "spawn" looks on rerun's default port (SPAWN_PORT), else
    starts one there where a window can open; an address is taken as given."""
    target = check_target(target)
    if target != SPAWN:
        return Viewer(target, "found" if listening(*address(target)) else "awaited")
    port = SPAWN_PORT
    if listening("127.0.0.1", port):
        return Viewer(url_for(port), "found")
    why = no_display()
    if why:
        return Viewer(None, "none", f"{why}; nothing listens on port {port}")
    pid, why = spawn_viewer(port)
    return Viewer(url_for(port), "spawned", f"pid {pid}, port {port}") if pid else Viewer(None, "none", why)


class LiveView:
    """One live stream into the viewer at `url`. `log(fn)` runs fn(rec) and never raises; `close()` ends it."""

    def __init__(self, url: str, name: str, blueprint: rrb.Blueprint, recording_id: str | None = None):
        self.url = url
        self.rec = None
        self.failed: str | None = None
        try:
            rec = rr.RecordingStream(APP_ID, recording_id=recording_id or str(uuid.uuid4()))
            rec.connect_grpc(url)  # connects in the background; retries until a viewer listens there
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

    def close(self, timeout_s: float | None = None) -> None:
        """Wait for the viewer to take what is queued: at most DRAIN_S where it listens (a loaded
        machine's viewer takes a last image in more than a second), FLUSH_S where it does not. The
        stream is kept, not dropped: dropping it waits up to 5 s more for a viewer; the helper
        exits after this instead."""
        if self.rec is None:
            return
        if timeout_s is None:
            timeout_s = DRAIN_S if listening(*address(self.url)) else FLUSH_S
        try:
            self.rec.flush(timeout_sec=timeout_s)
        except Exception:  # noqa: BLE001 - no viewer took it: what is queued is dropped
            pass
        self.log = lambda fn: None  # nothing more goes out

    def __enter__(self):
        return self

    def __exit__(self, *exc):
        self.close()
        return False


class LiveOptimisation:
    """An optimisation as it runs, in the layout of its recording: the history's charts, the best
    genes, the population planes and the report, one generation at a time on the `generation`
    timeline, and the tab *Best design* (`eye`: its 3D view's eye as `scene.eye_of` gives it; None:
    no such tab), which the run fills itself when it ends (`Live.best`). The planes span the design
    space's bounds; colours follow the fitness range seen so far. `recording_id`: the recording's
    (the run's own stream logs into it too)."""

    def __init__(self, target: str, genes, units, lower, upper, label: str = "optimisation", eye=None,
                 recording_id: str | None = None):
        from twin.recording.files import GEN_TIMELINE
        from twin.recording.optimization import optimisation_tabs

        self.genes, self.units = tuple(genes), units
        self.lo, self.hi = np.asarray(lower, float), np.asarray(upper, float)
        self.fit, self.rows, self.sizes = None, [], []
        tabs = optimisation_tabs(self.genes, units, population=bool(self.genes), pareto=False,
                                 best_eye=eye_controls(eye) if eye else None)
        self.view = LiveView(target, label, stored_blueprint(rrb.Tabs(*tabs), GEN_TIMELINE), recording_id)
        self.best_tab = eye is not None

    def _report(self, best_ok: bool | None = None) -> None:
        from twin.recording.optimization import optimisation_report

        text = optimisation_report(self.rows, self.units, fit_range=self.fit if self.genes else None,
                                   best_ok=best_ok, live=self.best_tab)
        self.view.log(lambda rec: rec.log("report", rr.TextDocument(text, media_type=rr.MediaType.MARKDOWN),
                                          static=True))

    def generation(self, row: dict, designs: np.ndarray, fitness: np.ndarray) -> None:
        """One generation: its history row (`record_optimization`'s keys) and population (n, genes)."""
        from twin.recording.optimization import log_population, fitness_range, log_history

        f = np.asarray(fitness, float)
        lo, hi = fitness_range(f)
        self.fit = (lo, hi) if self.fit is None else (min(self.fit[0], lo), max(self.fit[1], hi))
        self.rows.append(row)
        gen = np.array([int(row["generation"])])

        def send(rec):
            log_history(rec, [row], self.genes, self.units)
            if self.genes:
                log_population(rec, gen, self.genes, [np.asarray(designs, float)], [f], self.lo, self.hi,
                                *self.fit, self.units)

        self.view.log(send)
        self._report()

    def close(self) -> None:
        self.view.close()


class LiveSweep:
    """A sweep as it runs, in the layout of its recording (tab *Population*: the planes of its
    design space and the report; tab *Best design*, `eye` and `recording_id` as for
    LiveOptimisation): every design finished so far in the planes, coloured by fitness, and beside
    the report the count, feasible count and best fitness so far, chunk by chunk on the `designs`
    timeline."""

    def __init__(self, target: str, genes, units, lower, upper, fitness: str, label: str = "sweep", eye=None,
                 recording_id: str | None = None):
        from twin.recording.optimization import BEST_TAB, PLANE_BOUNDS, gene_planes, plane_name
        from twin.recording.simulation import best_design_views

        self.genes, self.units, self.key = tuple(genes), units, fitness
        self.lo, self.hi = np.asarray(lower, float), np.asarray(upper, float)
        self.done, self.feasible, self.best_fit, self.total, self.fit = 0, 0, 0.0, 0.0, None
        self.best_design: dict[str, float] = {}
        upto = rr.VisibleTimeRange(SWEEP_TIMELINE, start=rr.TimeRangeBoundary.infinite(),
                                   end=rr.TimeRangeBoundary.cursor_relative())
        planes = [rrb.Spatial2DView(origin=f"/design_space/{plane_name(self.genes, p)}",
                                    name=f"Population: {self.genes[p[1]]} vs {self.genes[p[0]]}",
                                    visual_bounds=PLANE_BOUNDS, time_ranges=upto)
                  for p in gene_planes(len(self.genes))] if len(self.genes) > 1 else []
        hidden = HIDDEN_LEGEND
        report = rrb.Vertical(rrb.TextDocumentView(origin="/report", name="Report"),
                              rrb.TimeSeriesView(origin="/progress/count", name="Designs: done grey, feasible green",
                                                 plot_legend=hidden),
                              rrb.TimeSeriesView(origin="/progress/best", name=f"Best {fitness} so far",
                                                 plot_legend=hidden))
        tabs = [rrb.Grid(*planes, report, name="Population")]
        if eye is not None:
            tabs.append(best_design_views(None, "best/", name=BEST_TAB, eye_controls=eye_controls(eye)))
        self.view = LiveView(target, label, stored_blueprint(rrb.Tabs(*tabs), SWEEP_TIMELINE), recording_id)
        self.best_tab = eye is not None
        self.view.log(lambda rec: (
            rec.log("progress/count", rr.SeriesLines(names=["done", "feasible"], colors=[(90, 90, 90), (0, 150, 90)]),
                    static=True),
            rec.log("progress/best", rr.SeriesLines(names=[f"best {fitness}"], colors=[(220, 60, 40)]), static=True)))

    def _report(self, best_ok: bool | None = None) -> None:
        from twin.recording.optimization import optimisation_report

        row = dict(generation=0, best_fitness=self.best_fit, mean_fitness=self.total / max(self.done, 1),
                   total_fitness=self.total, dead=self.done - self.feasible, evaluations=self.done,
                   best_design=self.best_design or {"-": float("nan")})
        text = optimisation_report([row], self.units, self.done, self.fit if len(self.genes) > 1 else None, best_ok,
                                   sweep=True, timeline=SWEEP_TIMELINE, live=self.best_tab)
        self.view.log(lambda rec: rec.log("report", rr.TextDocument(text, media_type=rr.MediaType.MARKDOWN),
                                          static=True))

    def chunk(self, designs: np.ndarray, fitness: np.ndarray, feasible: np.ndarray) -> None:
        """One finished chunk: its designs (n, genes), their fitness (0: dead or stepping) and which
        are feasible (twin.core.metrics.feasible, as the sweep counts them)."""
        from twin.recording.optimization import log_population, fitness_range

        f = np.asarray(fitness, float)
        self.done += len(f)
        alive = np.asarray(feasible, bool)
        self.feasible += int(alive.sum())
        self.total += float(f[alive].sum())
        if alive.any() and float(f[alive].max()) > self.best_fit:
            i = int(np.flatnonzero(alive)[np.argmax(f[alive])])
            self.best_fit = float(f[i])
            self.best_design = dict(zip(self.genes, map(float, np.asarray(designs, float)[i])))
        lo, hi = fitness_range(f)
        self.fit = (lo, hi) if self.fit is None else (min(self.fit[0], lo), max(self.fit[1], hi))

        def send(rec):
            rec.set_time(SWEEP_TIMELINE, sequence=self.done)
            rec.log("progress/count", rr.Scalars([self.done, self.feasible]))
            rec.log("progress/best", rr.Scalars(self.best_fit))
            if len(self.genes) > 1:
                log_population(rec, np.array([self.done]), self.genes, [np.asarray(designs, float)], [f],
                                self.lo, self.hi, *self.fit, self.units, timeline=SWEEP_TIMELINE,
                                dead_label="infeasible")

        self.view.log(send)
        self._report()

    def close(self) -> None:
        self.view.close()


class LiveEnvelope:
    """A safe-speed envelope as it runs: its charts and heat map redrawn as each chunk of cells
    finishes (cells not yet run are light grey)."""

    def __init__(self, target: str, masses, rpms, clearance_mm: float, label: str = "safe-speed envelope",
                 recording_id: str | None = None):
        from twin.recording.envelope import ENVELOPE_TIMELINE, envelope_layout

        self.masses, self.rpms = np.asarray(masses, float), np.asarray(rpms, float)
        shape = (len(self.masses), len(self.rpms))
        self.margin, self.excursion = np.full(shape, np.nan), np.full(shape, np.nan)
        self.safe = np.ones(shape, bool)
        self.clearance_mm = float(clearance_mm)
        self.view = LiveView(target, label, stored_blueprint(envelope_layout(), ENVELOPE_TIMELINE), recording_id)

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

    def __init__(self, target: str, label: str = "calibration", recording_id: str | None = None):
        self.round, self.best = 0, np.inf
        hidden = HIDDEN_LEGEND
        layout = rrb.Horizontal(
            rrb.Vertical(rrb.TimeSeriesView(origin="/cost", name="Cost: best of the round grey, best so far red",
                                            plot_legend=hidden),
                         rrb.TimeSeriesView(origin="/residuals", name="Relative residuals of the best so far "
                                                                     "(hover for each)", plot_legend=hidden)),
            rrb.TimeSeriesView(origin="/parameters", name="Parameters of the best so far (hover for each)",
                               plot_legend=hidden))
        self.view = LiveView(target, label, stored_blueprint(layout, CAL_TIMELINE), recording_id)

    def batch(self, names, points: np.ndarray, residuals: np.ndarray, keys=()) -> None:
        points, residuals = np.asarray(points, float), np.asarray(residuals, float)
        cost = np.sum(residuals ** 2, axis=1)
        i = int(np.argmin(cost))
        improved = cost[i] < self.best
        self.best = min(self.best, float(cost[i]))
        self.round += 1

        def send(rec):
            if self.round == 1:
                rec.log("cost/round", rr.SeriesLines(names=["best of the round"], colors=[(150, 150, 150)]),
                        static=True)
                rec.log("cost/best", rr.SeriesLines(names=["best so far"], colors=[(220, 60, 40)]), static=True)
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


def _serve(kind: str, url: str) -> int:
    """The helper process: its settings, then every step, from stdin until the run closes it. The
    input is data (JSON frames, see encode); anything else stops the helper with one line, status 2.
    It says it is ready (one byte on stdout) once its view is set up, and ends at most DRAIN_S
    after its last step (FLUSH_S where no viewer listens): what the viewer has not taken by then
    is dropped (the run's files hold it)."""
    if kind not in KINDS:
        print(f"twin live view: unknown kind {kind!r}; expected one of {', '.join(KINDS)}", file=sys.stderr)
        return 2
    frames = _frames(sys.stdin.buffer)
    view, status = None, 0
    try:
        settings = next(frames, None)
        if settings is None:
            return 0
        if not isinstance(settings, dict):
            raise BadStep("settings that are not a JSON object")
        try:
            view = KINDS[kind](url, **settings)
        except TypeError as e:
            raise BadStep(f"settings the {kind} view does not take ({e})") from None
        sys.stdout.buffer.write(b"r")
        sys.stdout.buffer.flush()
        for method, args in _steps(kind, frames):
            try:
                getattr(view, method)(*args)
            except (TypeError, ValueError, IndexError, KeyError) as e:
                raise BadStep(f"a {method} step with arguments it does not take ({' '.join(str(e).split())})") from None
    except BadStep as e:
        print(f"twin live view: malformed input: {e}; the live view stops", file=sys.stderr)
        status = 2
    except (KeyboardInterrupt, OSError):
        pass
    finally:
        if view is not None:
            view.close()
        sys.stderr.flush()
        os._exit(status)  # not the SDK's own shutdown, which waits on a viewer that may never come
    return status


class Live:
    """The run's side of a live view: `send` queues a step for the helper process and never waits.

    `viewer` says where the view goes (`find_viewer`); where no viewer could start there is no
    helper and `send` does nothing. The helper is its own process (its own session: Ctrl-C in the
    run's terminal reaches the run, which closes it in order); a thread of the run writes the
    queued steps to its stdin. `close` ends the input and gives the helper CLOSE_S to pass on the
    rest (a run that ends before its helper has started first waits for that start, at most
    START_S), then ends it: no helper outlives the run. A run killed outright closes the helper's
    input all the same: the helper passes on what it was given and ends DRAIN_S after at most."""

    def __init__(self, kind: str, viewer: Viewer, settings: dict):
        if kind not in KINDS:
            raise InputError(f"unknown live view {kind!r}; expected one of {', '.join(KINDS)}")
        self.kind, self.viewer, self.target = kind, viewer, viewer.url
        self.dropped, self.ended = 0, False
        self.process = self.writer = None
        self.ready = threading.Event()
        self.recording_id = str(uuid.uuid4())  # the helper's stream and the run's own (`best`) log into one recording
        self.streams: list = []
        if viewer.url is None:
            return
        settings = {**settings, "recording_id": self.recording_id}
        src = str(Path(__file__).resolve().parents[2])  # the helper imports this twin, whatever the path
        env = {**os.environ, "RUST_LOG": "off",  # the SDK's own lines (no viewer yet, retries) stay out
               "PYTHONPATH": os.pathsep.join([src, *filter(None, [os.environ.get("PYTHONPATH")])])}
        self.process = subprocess.Popen([sys.executable, "-m", "twin.recording.live", kind, viewer.url],
                                        stdin=subprocess.PIPE, stdout=subprocess.PIPE, env=env,
                                        start_new_session=True)
        self.steps: queue.Queue = queue.Queue(QUEUE)
        self.steps.put(settings)
        threading.Thread(target=self._wait_ready, name=f"twin live {kind} start", daemon=True).start()
        self.writer = threading.Thread(target=self._write, name=f"twin live {kind}", daemon=True)
        self.writer.start()

    @property
    def on(self) -> bool:
        """Whether steps go anywhere (a viewer was found, started or is awaited)."""
        return self.process is not None

    def _wait_ready(self) -> None:
        with contextlib.suppress(OSError, ValueError):
            self.process.stdout.read(1)  # its ready byte, or end of file if it died first
        self.ready.set()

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
        if self.writer is None:
            return
        try:
            self.steps.put_nowait([method, list(args)])
        except queue.Full:
            self.dropped += 1

    def best(self, twin, traj, metrics, windows, units=None) -> bool:
        """The best design's run into the live view's tab *Best design*, as its recording holds it
        under `best/` (the machine at rest from the start of the timeline on). A run is no step to
        send the helper (its input is data), so the run logs it itself, through a stream of its own
        into the same recording, and waits at most DRAIN_S for the viewer to take it (the run's last step); nothing
        where no viewer listens now. Whether it was sent."""
        rest = {"optimisation": GEN_TIMELINE, "sweep": SWEEP_TIMELINE}.get(self.kind)
        if not self.on or rest is None or not listening(*address(self.target)):
            return False
        from twin.recording.simulation import log_simulation

        model = twin.compile(traj.design, traj.machine)
        rec = rr.RecordingStream(APP_ID, recording_id=self.recording_id)
        self.streams.append(rec)  # kept while the run lives: a stream dropped waits on its viewer
        try:
            rec.connect_grpc(self.target)
            log_simulation(rec, twin, model, traj, metrics, windows, "best/", SIM_TIMELINE, (rest, 0), units,
                           static_charts=True)
            rec.flush(timeout_sec=DRAIN_S)
        except Exception:  # noqa: BLE001 - a viewer that did not take it never stops the run
            return False
        return True

    def close(self) -> None:
        if self.writer is None:
            return
        self.ready.wait(START_S)
        deadline = time.monotonic() + CLOSE_S
        try:
            self.steps.put(None, timeout=CLOSE_S)
        except queue.Full:
            self.dropped += 1
        self.writer.join(max(0.0, deadline - time.monotonic()))
        try:
            self.process.wait(max(0.0, deadline - time.monotonic()))
        except subprocess.TimeoutExpired:
            self.ended = True
            with contextlib.suppress(ProcessLookupError):
                os.killpg(self.process.pid, signal.SIGKILL)  # its own session: the helper and nothing else
            self.process.wait()
        self.writer.join(FLUSH_S)  # its pipe is closed now
        self.writer = None
        with contextlib.suppress(OSError):
            self.process.stdout.close()
        if self.dropped or self.ended:
            what = [f"fell behind and skipped {self.dropped} step(s)"] if self.dropped else []
            what += [f"was still passing steps on {CLOSE_S:g} s after the run and was stopped"] if self.ended else []
            print(f"twin: the live view {' and '.join(what)}; the run's files hold everything", file=sys.stderr)

    def __enter__(self):
        return self

    def __exit__(self, *exc):
        self.close()
        return False


def open_live(kind: str, target: str | None, **settings) -> Live | None:
    """A live view of `kind` at `target` (None: no view; see `find_viewer`); settings go to the
    kind's class. Where no viewer could start the Live is off (`live.on` False, `live.viewer` says why)."""
    return None if target is None else Live(kind, find_viewer(target), settings)


if __name__ == "__main__":
    sys.exit(_serve(sys.argv[1], sys.argv[2]))
