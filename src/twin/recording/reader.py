"""Reading a finished recording back with rerun's own reader (`rerun.chunk.RrdReader`)."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pyarrow as pa
from rerun.chunk import RrdReader

from twin.errors import InputError
from twin.recording.files import SIM_TIMELINE


class RecordingReader:
    """A finished .rrd read back with rerun's own reader: entity paths, series, texts, blueprints."""

    def __init__(self, path: str | Path):
        p = Path(path)
        if not p.is_file():
            raise InputError(f"recording {str(p)!r} not found")
        self.path = p
        self._reader = RrdReader(str(p))
        self.chunks = self._reader.stream().to_chunks()

    @property
    def recordings(self):
        return self._reader.recordings()

    @property
    def blueprints(self):
        return self._reader.blueprints()

    def blueprint_chunks(self):
        return self._reader.stream(store=self._reader.blueprints()[0]).to_chunks()

    def view_names(self) -> set[str]:
        """Display names of the views and containers in the stored blueprint."""
        out = set()
        for c in self.blueprint_chunks():
            rb = c.to_record_batch()
            for n in rb.schema.names:
                if n.endswith("display_name"):
                    out.update(v for row in rb.column(n).to_pylist() for v in (row or []))
        return out

    @property
    def entities(self) -> set[str]:
        return {c.entity_path for c in self.chunks}

    def _batches(self, entity: str, static: bool):
        path = entity if entity.startswith("/") else f"/{entity}"
        for c in self.chunks:
            if c.entity_path == path and c.is_static == static:
                yield c.to_record_batch()

    def column(self, entity: str, component: str, timeline: str):
        """(times, rows) of a temporal component, e.g. ("plots/displacement/x", "Scalars:scalars", "sim_time").

        Times are seconds for duration timelines and integers for sequence timelines, sorted;
        rows are one numpy array per logged row (a batch of values).
        """
        ts, rows = [], []
        for rb in self._batches(entity, static=False):
            names_ = rb.schema.names
            col = [n for n in names_ if n.endswith(component)]
            if not col or timeline not in names_:
                continue
            tc = rb.column(timeline)
            scale = 1e-9 if pa.types.is_duration(tc.type) else 1
            ts.append(tc.cast(pa.int64()).to_numpy() * scale)
            rows += [np.asarray(v) if v is not None else None for v in rb.column(col[0]).to_pylist()]
        if not ts:
            raise KeyError(f"no {component} on timeline {timeline} at {entity} in {self.path}")
        t = np.concatenate(ts)
        order = np.argsort(t, kind="stable")
        return t[order], [rows[i] for i in order]

    def series(self, entity: str, timeline: str = SIM_TIMELINE) -> tuple[np.ndarray, np.ndarray]:
        """(t, values) of a Scalars entity: values (n,) for one series, (n, k) for k series."""
        t, rows = self.column(entity, "Scalars:scalars", timeline)
        v = np.stack(rows)
        return t, (v[:, 0] if v.shape[1] == 1 else v)

    def static(self, entity: str, component: str) -> list:
        """The static value(s) of a component, e.g. ("report", "TextDocument:text")."""
        out = []
        for rb in self._batches(entity, static=True):
            col = [n for n in rb.schema.names if n.endswith(component)]
            if col:
                out += rb.column(col[0]).to_pylist()
        if not out:
            raise KeyError(f"no static {component} at {entity} in {self.path}")
        return out

    def text(self, entity: str = "report") -> str:
        """A static TextDocument's text (the last one logged)."""
        v = self.static(entity, "TextDocument:text")[-1]
        return v[0] if isinstance(v, list) else v


def read_series(path: str | Path, entity: str, timeline: str = SIM_TIMELINE) -> tuple[np.ndarray, np.ndarray]:
    """(t, values) of one Scalars entity of a recording (see `RecordingReader.series`)."""
    return RecordingReader(path).series(entity, timeline)
