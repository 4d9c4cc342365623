"""An optimisation's checkpoint, as data: a JSON file that is read against a schema, never executed.

A run is deterministic in its settings and its evaluations, so a checkpoint holds what makes it
(the model's text, settings, space, machine, profile, windows, integration options, load cases) and
what it has simulated (every design and its measures, in the order they were first simulated), plus
the history it recorded. A resume runs the optimiser again from the start, taking each design from
the checkpoint as the run asks for it and simulating only what the checkpoint lacks; the recorded
history is checked generation by generation on the way, so a file that does not replay is refused.
Nothing in the file is code: every field is checked against the type its dataclass declares, and
anything else (a pickle, another JSON, an unknown or missing field) is refused by name.
"""

from __future__ import annotations

import base64
import dataclasses
import json
import math
import types
import typing
from pathlib import Path

from twin.core.design import Design
from twin.core.errors import InputError
from twin.core.machine import Machine
from twin.core.metrics import Metrics, Windows
from twin.core.output import atomic_write_bytes
from twin.core.profiles import SpinProfile
from twin.core.space import DesignSpace, Gene
from twin.evaluation.loads import Case, LoadResult
from twin.model.files import Files
from twin.model.twin_model import TwinModel
from twin.sim.options import SimOptions
from twin.studies.optimize.settings import GASettings

FORMAT = "twin optimize checkpoint"
CHECKPOINT_VERSION = 4  # 3-4: JSON, replayed on resume (4: the polish's restarts); 1-2 were pickles, refused unread

_NONFINITE = {"NaN": math.nan, "Infinity": math.inf, "-Infinity": -math.inf}
_CLASSES = (GASettings, DesignSpace, Gene, Machine, SpinProfile, Windows, SimOptions, Metrics, LoadResult, Case,
            Files)


class _Bad(Exception):
    """A field that does not match the schema: where it is and what is wrong."""


def _float_out(v: float):
    v = float(v)
    if math.isfinite(v):
        return v
    return "NaN" if math.isnan(v) else ("Infinity" if v > 0 else "-Infinity")


def _encode(v):
    """A value of a schema'd field as plain JSON (floats non-finite as strings, bytes as base64)."""
    if isinstance(v, Design):
        return [[n, _float_out(x)] for n, x in v.items()]
    if dataclasses.is_dataclass(v):
        return {f.name: _encode(getattr(v, f.name)) for f in dataclasses.fields(v)}
    if isinstance(v, bool) or v is None or isinstance(v, (str, int)) and not isinstance(v, float):
        return v
    if isinstance(v, float):
        return _float_out(v)
    if isinstance(v, bytes):
        return base64.b64encode(v).decode("ascii")
    if isinstance(v, (tuple, list)):
        return [_encode(x) for x in v]
    if isinstance(v, dict):
        return {str(k): _encode(x) for k, x in v.items()}
    raise _Bad(f"a value of type {type(v).__name__} cannot be written as data")


def _decode(tp, v, where: str):
    """v (parsed JSON) as the type tp declares, or _Bad naming where and why."""
    origin, args = typing.get_origin(tp), typing.get_args(tp)
    if origin in (typing.Union, types.UnionType):
        for a in sorted(args, key=lambda a: a is type(None)):  # None last: "NaN" is a float, not a miss
            try:
                return _decode(a, v, where)
            except _Bad:
                continue
        raise _Bad(f"{where}: {json.dumps(v)[:40]} is none of {tp}")
    if tp is type(None):
        if v is not None:
            raise _Bad(f"{where}: expected null")
        return None
    if tp is bool:
        if not isinstance(v, bool):
            raise _Bad(f"{where}: expected true or false")
        return v
    if tp is int:
        if isinstance(v, bool) or not isinstance(v, int):
            raise _Bad(f"{where}: expected an integer")
        return v
    if tp is float:
        if isinstance(v, str) and v in _NONFINITE:
            return _NONFINITE[v]
        if isinstance(v, bool) or not isinstance(v, (int, float)):
            raise _Bad(f"{where}: expected a number")
        return float(v)
    if tp is str:
        if not isinstance(v, str):
            raise _Bad(f"{where}: expected a string")
        return v
    if tp is bytes:
        try:
            return base64.b64decode(v.encode("ascii"), validate=True)
        except (AttributeError, ValueError):
            raise _Bad(f"{where}: expected base64 text") from None
    if tp is Design:
        if not isinstance(v, list) or not all(isinstance(p, list) and len(p) == 2 for p in v):
            raise _Bad(f"{where}: expected a design, [[name, value], ...]")
        try:
            return Design.of([_decode(str, p[0], where) for p in v], [_decode(float, p[1], where) for p in v])
        except InputError as e:
            raise _Bad(f"{where}: {e}") from None
    if origin is tuple:
        if not isinstance(v, list):
            raise _Bad(f"{where}: expected a list")
        if len(args) == 2 and args[1] is Ellipsis:
            return tuple(_decode(args[0], x, f"{where}[{i}]") for i, x in enumerate(v))
        if len(v) != len(args):
            raise _Bad(f"{where}: expected {len(args)} values")
        return tuple(_decode(a, x, f"{where}[{i}]") for i, (a, x) in enumerate(zip(args, v)))
    if tp is dict or origin is dict:  # Metrics.extra: names to numbers or flags
        if not isinstance(v, dict):
            raise _Bad(f"{where}: expected an object")
        return {k: _decode(bool | float, x, f"{where}.{k}") for k, x in v.items()}
    if tp in _CLASSES:
        return _dataclass(tp, v, where)
    raise _Bad(f"{where}: no schema for {tp}")


def _dataclass(cls, v, where: str):
    if not isinstance(v, dict):
        raise _Bad(f"{where}: expected an object ({cls.__name__})")
    hints = typing.get_type_hints(cls)
    fields = [f for f in dataclasses.fields(cls) if f.init]
    names = {f.name for f in fields}
    unknown = sorted(set(v) - names)
    if unknown:
        raise _Bad(f"{where}: unknown field {unknown[0]!r}")
    missing = [f.name for f in fields if f.name not in v]
    if missing:
        raise _Bad(f"{where}: missing field {missing[0]!r}")
    values = {f.name: _decode(hints[f.name], v[f.name], f"{where}.{f.name}") for f in fields}
    try:
        return cls(**values)
    except InputError as e:
        raise _Bad(f"{where}: {e}") from None


@dataclasses.dataclass
class Checkpoint:
    """What a checkpoint holds. cache: (design values in the space's base order, result) in the order
    the run first simulated them; history: the generations it recorded, as Generation.as_dict gives them."""

    settings: GASettings
    space: DesignSpace
    machine: Machine | None  # None: a run without a model, whose evaluator stands for the simulation
    profile: SpinProfile
    windows: Windows
    options: SimOptions
    cache: list[tuple[tuple[float, ...], Metrics | LoadResult]]
    history: list[dict]
    model: tuple[str, str, Files] | None = None  # (xml, where, files); None for a run without a model
    loads: tuple[Case, ...] | None = None  # the load cases the evaluator ran, whole

    def twin(self) -> TwinModel | None:
        return TwinModel(*self.model) if self.model is not None else None


_HEADER = {"format": str, "version": int}
_BODY = {"settings": GASettings, "space": DesignSpace, "machine": Machine | None, "profile": SpinProfile,
         "windows": Windows, "options": SimOptions, "model": dict | None, "loads": tuple[Case, ...] | None,
         "cache": dict, "history": list}
_HISTORY = {"generation": int, "best_fitness": float, "mean_fitness": float, "total_fitness": float, "dead": int,
            "evaluations": int, "best_design": dict}


def checkpoint_bytes(ck: Checkpoint) -> bytes:
    """The checkpoint as JSON text (InputError if a result is of a type a checkpoint cannot hold)."""
    kinds = {type(m) for _, m in ck.cache}
    if not kinds <= {Metrics, LoadResult}:
        other = next(iter(kinds - {Metrics, LoadResult}))
        raise InputError(f"a checkpoint holds Metrics or LoadResult results; the evaluator gave {other.__name__}: "
                         "run without a checkpoint")
    names = ck.space.base.names
    try:
        doc = {"format": FORMAT, "version": CHECKPOINT_VERSION, "settings": _encode(ck.settings),
               "space": _encode(ck.space), "machine": None if ck.machine is None else _encode(ck.machine),
               "profile": _encode(ck.profile),
               "windows": _encode(ck.windows), "options": _encode(ck.options),
               "model": None if ck.model is None else {"xml": ck.model[0], "where": ck.model[1],
                                                        "files": _encode(ck.model[2])},
               "loads": None if ck.loads is None else _encode(tuple(ck.loads)),
               "cache": {"names": list(names), "designs": [[_float_out(x) for x in t] for t, _ in ck.cache],
                         "results": [{"load_result" if isinstance(m, LoadResult) else "metrics": _encode(m)}
                                     for _, m in ck.cache]},
               "history": [{k: _encode(v) for k, v in g.items()} for g in ck.history]}
    except _Bad as e:
        raise InputError(f"checkpoint: {e}") from None
    return json.dumps(doc, allow_nan=False, separators=(",", ":")).encode()


def write_checkpoint(path: str | Path, ck: Checkpoint) -> None:
    atomic_write_bytes(path, checkpoint_bytes(ck))


def load_checkpoint(path: str | Path) -> Checkpoint:
    """A checkpoint read back and checked field by field; InputError naming what is wrong otherwise."""
    p = Path(path)
    name = repr(str(p))
    try:
        raw = p.read_bytes()
    except FileNotFoundError:
        raise InputError(f"checkpoint {name} not found") from None
    except OSError as e:
        raise InputError(f"checkpoint {name} cannot be read: {e.strerror}") from None
    try:
        doc = json.loads(raw.decode("utf-8"), parse_constant=lambda c: (_ for _ in ()).throw(ValueError(c)))
    except (UnicodeDecodeError, ValueError):
        raise InputError(f"{name} is not a twin optimize checkpoint (not JSON text; checkpoints of twin before "
                         f"version 3 were pickles, which twin does not read: start the run again)"
                         ) from None
    if not isinstance(doc, dict) or doc.get("format") != FORMAT:
        raise InputError(f"{name} is not a twin optimize checkpoint (no \"format\": {json.dumps(FORMAT)})")
    if doc.get("version") != CHECKPOINT_VERSION:
        raise InputError(f"checkpoint {name} is of version {json.dumps(doc.get('version'))}; this twin reads "
                         f"version {CHECKPOINT_VERSION}: start the run again")
    try:
        return _read(doc)
    except _Bad as e:
        raise InputError(f"checkpoint {name} is malformed: {e}") from None


def _read(doc: dict) -> Checkpoint:
    unknown = sorted(set(doc) - set(_HEADER) - set(_BODY))
    if unknown:
        raise _Bad(f"unknown field {unknown[0]!r}")
    missing = [k for k in _BODY if k not in doc]
    if missing:
        raise _Bad(f"missing field {missing[0]!r}")
    got = {k: _decode(tp, doc[k], k) for k, tp in _BODY.items() if tp not in (dict, list, dict | None)}
    model = doc["model"]
    if model is not None:
        if not isinstance(model, dict) or set(model) != {"xml", "where", "files"}:
            raise _Bad("model: expected an object with xml, where and files")
        model = (_decode(str, model["xml"], "model.xml"), _decode(str, model["where"], "model.where"),
                 _dataclass(Files, model["files"], "model.files"))
    space: DesignSpace = got["space"]
    cache = doc["cache"]
    if not isinstance(cache, dict) or set(cache) != {"names", "designs", "results"}:
        raise _Bad("cache: expected an object with names, designs and results")
    names = _decode(tuple[str, ...], cache["names"], "cache.names")
    if names != space.base.names:
        raise _Bad(f"cache.names: {', '.join(names)} are not the space's variables {', '.join(space.base.names)}")
    designs = _decode(tuple[tuple[float, ...], ...], cache["designs"], "cache.designs")
    results = cache["results"]
    if not isinstance(results, list) or len(results) != len(designs):
        raise _Bad("cache.results: expected one result per design")
    entries, seen = [], set()
    for i, (t, r) in enumerate(zip(designs, results)):
        if len(t) != len(names):
            raise _Bad(f"cache.designs[{i}]: expected {len(names)} values")
        if t in seen:
            raise _Bad(f"cache.designs[{i}]: a design given twice")
        seen.add(t)
        if not isinstance(r, dict) or len(r) != 1 or next(iter(r)) not in ("metrics", "load_result"):
            raise _Bad(f"cache.results[{i}]: expected {{\"metrics\": ...}} or {{\"load_result\": ...}}")
        kind, body = next(iter(r.items()))
        entries.append((t, _dataclass(Metrics if kind == "metrics" else LoadResult, body, f"cache.results[{i}]")))
    history = doc["history"]
    if not isinstance(history, list):
        raise _Bad("history: expected a list")
    rows = []
    for i, g in enumerate(history):
        if not isinstance(g, dict) or set(g) != set(_HISTORY):
            raise _Bad(f"history[{i}]: expected the fields {', '.join(_HISTORY)}")
        row = {k: _decode(tp, g[k], f"history[{i}].{k}") for k, tp in _HISTORY.items() if tp is not dict}
        bd = g["best_design"]
        if not isinstance(bd, dict):
            raise _Bad(f"history[{i}].best_design: expected an object")
        row["best_design"] = {k: _decode(float, x, f"history[{i}].best_design.{k}") for k, x in bd.items()}
        rows.append({k: row[k] for k in _HISTORY})
    return Checkpoint(settings=got["settings"], space=space, machine=got["machine"], profile=got["profile"],
                      windows=got["windows"], options=got["options"], cache=entries, history=rows, model=model,
                      loads=got["loads"])
