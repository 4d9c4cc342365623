"""Reading a finished recording back with rerun's own reader (`rerun.chunk.RrdReader`): its data,
and its stored blueprint (the time panel's timeline, and every view with what it shows)."""

from __future__ import annotations

import dataclasses
import functools
import re
import uuid
from pathlib import Path

import numpy as np
import pyarrow as pa
from rerun.chunk import RrdReader

from twin.core.errors import InputError
from twin.recording.files import SIM_TIMELINE

TIMELINE_IN_NAME = re.compile(r"\(timeline: ([^)]+)\)")  # what files.timeline_tab writes


@dataclasses.dataclass(frozen=True)
class BlueprintView:
    """One view of a stored blueprint and the timeline it reads on: the one named by the nearest
    enclosing tab or container titled "... (timeline: NAME)", else the time panel's."""

    id: str  # the blueprint entity, "view/<uuid>"
    name: str
    kind: str  # rerun's view class: TimeSeries, 3D, 2D, TextDocument, ...
    origin: str
    query: tuple[str, ...]  # ViewContents rules: "$origin/**", "+ /path", "- /path/**"
    timeline: str | None


class RecordingReader:
    """A finished .rrd read back with rerun's own reader: entity paths, series, texts, blueprints
    (`recording`: which of the file's recordings, in the order they were written)."""

    def __init__(self, path: str | Path, recording: int = 0):
        p = Path(path)
        if not p.is_file():
            raise InputError(f"recording {str(p)!r} not found")
        self.path = p
        self._reader = RrdReader(str(p))
        stores = self._reader.recordings()  # a file a viewer saved may hold several (one per run it got)
        if not 0 <= recording < max(len(stores), 1):
            raise InputError(f"recording {str(p)!r} holds {len(stores)} recording(s), not a number {recording}")
        self.chunks = self._reader.stream(store=stores[recording] if stores else None).to_chunks()

    @property
    def recordings(self):
        return self._reader.recordings()

    @property
    def blueprints(self):
        return self._reader.blueprints()

    def blueprint_chunks(self):
        return self._reader.stream(store=self._reader.blueprints()[0]).to_chunks()

    @functools.cached_property
    def _blueprint(self) -> dict[str, dict[str, list]]:
        """Blueprint entity -> component -> the last value logged (a list: one row's batch)."""
        out: dict[str, dict[str, list]] = {}
        for c in self.blueprint_chunks():
            rb = c.to_record_batch()
            for f in rb.schema:
                if (f.metadata or {}).get(b"rerun:kind") == b"data":
                    for v in rb.column(f.name).to_pylist():
                        if v is not None:
                            out.setdefault(c.entity_path, {})[f.name] = v
        return out

    @property
    def time_panel_timeline(self) -> str | None:
        """The timeline the viewer opens on (None: the blueprint leaves it to the viewer)."""
        v = self._blueprint.get("/time_panel", {}).get("TimePanelBlueprint:timeline")
        return v[0] if v else None

    @property
    def panel_states(self) -> dict[str, str]:
        """How the viewer opens its panels: {"time_panel": "collapsed", ...} ("hidden", "collapsed"
        or "expanded"; a panel the blueprint leaves to the viewer is left out)."""
        names = {1: "hidden", 2: "collapsed", 3: "expanded"}
        out = {}
        for entity, components in self._blueprint.items():
            for key, value in components.items():
                if key.endswith("Blueprint:state") and value:
                    out[entity.strip("/")] = names.get(value[0], str(value[0]))
        return out

    def views(self) -> list[BlueprintView]:
        """Every view of the stored layout, depth first, with the timeline it reads on."""
        bp, out = self._blueprint, []

        def walk(ref: str, timeline: str | None) -> None:
            e = bp.get(f"/{ref}", {})
            name = (e.get("ContainerBlueprint:display_name") or e.get("ViewBlueprint:display_name") or [""])[0]
            m = TIMELINE_IN_NAME.search(name)
            timeline = m.group(1) if m else timeline
            if ref.startswith("container/"):
                for child in e.get("ContainerBlueprint:contents", []):
                    walk(child, timeline)
            else:
                query = bp.get(f"/{ref}/ViewContents", {}).get("ViewContents:query", ["$origin/**"])
                out.append(BlueprintView(ref, name, e["ViewBlueprint:class_identifier"][0],
                                         e.get("ViewBlueprint:space_origin", ["/"])[0],
                                         tuple(r.strip() for q in query for r in q.splitlines() if r.strip()),
                                         timeline))

        root = bp.get("/viewport", {}).get("ViewportBlueprint:root_container")
        if root:
            walk(f"container/{uuid.UUID(bytes=bytes(root[0]))}", self.time_panel_timeline)
        return out

    def view_properties(self, view: BlueprintView) -> dict[str, list]:
        """A view's stored properties, e.g. "EyeControls3D:position" -> [[x, y, z]]."""
        out: dict[str, list] = {}
        for entity, components in self._blueprint.items():
            if entity.startswith(f"/{view.id}/"):
                out.update(components)
        return out

    def shown(self, view: BlueprintView) -> set[str]:
        """The data entities a view's contents rules select (exclusions win over inclusions)."""
        def match(rule: str, path: str) -> bool:
            if rule.endswith("/**"):
                base = rule[:-3]
                return base in ("", "/") or path == base or path.startswith(base + "/")
            return path == rule

        rules = [(not r.startswith("-"), r.lstrip("+- ").replace("$origin", view.origin.rstrip("/")))
                 for r in view.query]
        return {e for e in self.entities
                if any(inc and match(r, e) for inc, r in rules) and not any(not inc and match(r, e)
                                                                              for inc, r in rules)}

    def unreadable_views(self) -> list[str]:
        """One line per view that would open empty or partly empty on its timeline: no timeline
        named, nothing shown, entities whose data lie only on other timelines, or a chart
        without a series on it. An empty list: every view opens ready to read."""
        timelines: dict[str, set[str]] = {}
        for c in self.chunks:
            timelines.setdefault(c.entity_path, set()).update([] if c.is_static else c.timeline_names)
        problems = []
        for v in self.views():
            shown = self.shown(v)
            where = f"view {v.name!r} ({v.origin})"
            if v.timeline is None:
                problems.append(f"{where}: no timeline named (time panel or tab title)")
            elif not shown:
                problems.append(f"{where}: shows no entity of the recording")
            elif hidden := sorted(e for e in shown if timelines[e] and v.timeline not in timelines[e]):
                others = sorted(set().union(*(timelines[e] for e in hidden)))
                problems.append(f"{where} on timeline {v.timeline}: {', '.join(hidden)} only on {', '.join(others)}")
            elif v.kind == "TimeSeries" and not any(v.timeline in timelines[e] for e in shown):
                problems.append(f"{where}: no series on timeline {v.timeline}")
        return problems

    def view_names(self) -> set[str]:
        """Display names of the views and containers in the stored blueprint."""
        return {name for components in self._blueprint.values() for key, names_ in components.items()
                if key.endswith("display_name") for name in names_}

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
