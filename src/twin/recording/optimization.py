"""Optimisation recordings: fitness history, best genes, populations and Pareto fronts per generation.

Genes are whatever variables the history's designs hold, by name; their units come from a `units`
mapping, else twin.core.design.UNITS for the paper's names, else none. The best genes are plotted one
chart per unit (lengths in mm), the population in planes of consecutive gene pairs.
"""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from pathlib import Path

import numpy as np
import rerun as rr
import rerun.blueprint as rrb

from twin.core.errors import InputError
from twin.core.metrics import Metrics, Windows, compute_metrics
from twin.recording import charts
from twin.recording.files import (GEN_TIMELINE, GREY, RED, SIM_TIMELINE, SWEEP_TIMELINE, RrdFile, check_path, label_of, log_series, md_table,
                                  open_viewer, timeline_tab, unit_of, values_of)
from twin.recording.palette import HIDDEN_LEGEND
from twin.recording.simulation import best_design_views, log_simulation

HISTORY_KEYS = ("generation", "best_fitness", "mean_fitness", "total_fitness", "dead", "evaluations", "best_design")

# Viridis, 6 anchors (dark blue = low fitness, yellow = high).
VIRIDIS = np.array([[68, 1, 84], [65, 68, 135], [42, 120, 142], [34, 168, 132], [122, 209, 81], [253, 231, 37]],
                   float)
GENE_COLORS = [(40, 160, 60), (200, 120, 20), (40, 110, 220), (150, 60, 170), (120, 200, 80), (240, 170, 60),
               (20, 150, 160), (200, 60, 110)]
GENE_COLOR_NAMES = ["green", "orange", "blue", "purple", "light green", "light orange", "teal", "pink"]
# Units shown scaled: lengths in mm read better than in m.
DISPLAY = {"m": (1e3, "mm")}
PLANE_BOUNDS = charts.bounds()  # every plane and front is a chart of the default size
POINT_R = 0.02  # a member's radius, scene units (the chart is 1 high); n members at one point: sqrt(n) times


def viridis_colors(f: np.ndarray, lo: float, hi: float) -> np.ndarray:
    """RGBA per fitness: viridis over [lo, hi]; dead (<= 0) or non-finite members grey."""
    f = np.asarray(f, float)
    u = np.clip(np.nan_to_num((f - lo) / (hi - lo if hi > lo else 1.0)), 0.0, 1.0)
    x = u * (len(VIRIDIS) - 1)
    i = np.minimum(x.astype(int), len(VIRIDIS) - 2)
    rgb = VIRIDIS[i] + (x - i)[:, None] * (VIRIDIS[i + 1] - VIRIDIS[i])
    rgb[~(np.isfinite(f) & (f > 0))] = GREY[:3]
    return np.concatenate([rgb, np.full((len(f), 1), 255.0)], axis=1).astype(np.uint8)


def _check_history(history, gene_names: Sequence[str] | None) -> tuple[list[dict], tuple[str, ...]]:
    """The history as plain dicts with best_design {gene: float}, and the gene names (default: the
    first best_design's keys, in order)."""
    if not isinstance(history, Sequence) or isinstance(history, (str, bytes)) or not history:
        raise InputError("optimisation history must be a non-empty list of dicts (one per generation)")
    out, genes = [], tuple(gene_names) if gene_names is not None else None
    if genes is not None and (not genes or len(set(genes)) != len(genes)):
        raise InputError(f"gene_names must be distinct names, at least one, got {list(genes)}")
    for i, h in enumerate(history):
        h = h.as_dict() if hasattr(h, "as_dict") else h  # twin.studies.optimize.Generation records
        if not isinstance(h, Mapping):
            raise InputError(f"optimisation history[{i}] must be a dict, got {type(h).__name__}")
        missing = [k for k in HISTORY_KEYS if k not in h]
        if missing:
            raise InputError(f"optimisation history[{i}] lacks keys {', '.join(missing)}")
        bd = values_of(h["best_design"], f"optimisation history[{i}]['best_design']")
        genes = genes if genes is not None else tuple(bd)
        if any(g not in bd for g in genes):
            raise InputError(f"optimisation history[{i}]['best_design'] needs keys {' '.join(genes)}")
        out.append({**h, "best_design": {g: bd[g] for g in genes}})
    gens = np.array([h["generation"] for h in out])
    if np.any(np.diff(gens) <= 0):
        raise InputError("optimisation history generations must increase")
    return out, genes


def _unit_groups(genes: Sequence[str], units: Mapping[str, str] | None) -> dict[str, list[str]]:
    """Genes grouped by unit, in order of first appearance: one chart each."""
    groups: dict[str, list[str]] = {}
    for g in genes:
        groups.setdefault(unit_of(g, units), []).append(g)
    return groups


def gene_planes(n: int) -> list[tuple[int, int]]:
    """Pairs of gene columns for the population planes: consecutive pairs, an odd last gene with the first."""
    pairs = [(i, i + 1) for i in range(0, n - 1, 2)]
    return pairs + [(n - 1, 0)] if n % 2 else pairs


def _per_generation(items, n: int, what: str) -> list | None:
    if items is None:
        return None
    items = list(items)
    if len(items) != n:
        raise InputError(f"{what} has {len(items)} entries but the history has {n} generations")
    return items


def _check_population(population, n_genes: int) -> tuple[list[np.ndarray], list[np.ndarray]]:
    designs, fitness = [], []
    for i, item in enumerate(population):
        try:
            d, f = item
        except (TypeError, ValueError):
            raise InputError(f"population[{i}] must be a pair (designs (n, {n_genes}), fitness (n,))") from None
        d, f = np.asarray(d, float), np.asarray(f, float)
        if d.ndim != 2 or d.shape[1] != n_genes or f.shape != (len(d),):
            raise InputError(f"population[{i}]: designs must be (n, {n_genes}) (one column per gene) and "
                             f"fitness (n,), got {d.shape} and {f.shape}")
        designs.append(d)
        fitness.append(f)
    return designs, fitness


def _check_pareto(pareto) -> list[np.ndarray]:
    fronts = []
    for i, p in enumerate(pareto):
        p = np.asarray(p, float)
        if p.size == 0:
            p = p.reshape(0, 2)
        if p.ndim != 2 or p.shape[1] != 2:
            raise InputError(f"pareto[{i}] must be an array (n, 2) of objective values, got shape {p.shape}")
        fronts.append(p)
    return fronts


def _range(values: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Per-column finite min and max; a column without spread gets a unit span."""
    v = values[np.all(np.isfinite(values), axis=1)]
    if not len(v):
        return np.zeros(values.shape[1]), np.ones(values.shape[1])
    lo, hi = v.min(axis=0), v.max(axis=0)
    return lo, np.where(hi > lo, hi, lo + 1.0)


def _axis(name: str, lo: float, hi: float, units) -> tuple[charts.Axis, float]:
    """A gene's axis in its display unit (m as mm) over [lo, hi] (SI) and the scale to it."""
    unit = unit_of(name, units)
    scale, shown = DISPLAY.get(unit, (1.0, unit))
    a, b = charts.padded(lo * scale, hi * scale)
    return charts.Axis(f"{name} [{shown}]" if shown else name, a, b), scale


def _plane_chart(genes, pair, lo, hi, units) -> tuple[charts.Chart, np.ndarray]:
    (ax, sx), (ay, sy) = (_axis(genes[g], lo[g], hi[g], units) for g in pair)
    return charts.Chart(ax, ay), np.array([sx, sy])


def plane_name(genes, pair) -> str:
    return rr.escape_entity_path_part("_".join(genes[g] for g in pair))


def _merge_members(pos: np.ndarray, fitness: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Members at the same point of a plane (a level grid repeats values) as one point each:
    (points, members there, best fitness there)."""
    if not len(pos):
        return pos, np.zeros(0, int), np.zeros(0)
    key = np.round(pos, 9)
    uniq, inverse, counts = np.unique(key, axis=0, return_inverse=True, return_counts=True)
    best = np.full(len(uniq), -np.inf)
    f = np.where(np.isfinite(fitness), fitness, -np.inf)
    np.maximum.at(best, inverse.ravel(), f)
    return uniq, counts, np.where(np.isfinite(best), best, np.nan)


def log_population(rec, gens, genes, designs, fitness, lo, hi, fit_lo, fit_hi, units=None,
                    timeline: str = GEN_TIMELINE, dead_label: str = "dead") -> None:
    """Each generation's designs as points in planes of consecutive gene pairs (axes in the genes'
    units), coloured by fitness (viridis, dead grey; a colour bar beside), members at the same
    point drawn once, larger by the square root of their number (`timeline`: a sequence)."""
    col = rr.TimeColumn(timeline, sequence=gens)
    for pair in gene_planes(len(genes)):
        pair = list(pair)
        plane = f"design_space/{plane_name(genes, pair)}"
        chart, scale = _plane_chart(genes, pair, lo, hi, units)
        chart.log(rec, plane)
        charts.colorbar(rec, f"{plane}/legend", chart, lambda v: viridis_colors(v, fit_lo, fit_hi), fit_lo, fit_hi,
                        "fitness", extra=[(dead_label, GREY)])
        pts, cols, radii, labels, counts = [], [], [], [], []
        for d, f in zip(designs, fitness):
            p, n, best = _merge_members(chart.points(*(d[:, pair] * scale).T), f)
            pts.append(p)
            cols.append(viridis_colors(best, fit_lo, fit_hi))
            radii.append(POINT_R * np.sqrt(n))
            labels += [f"{k} members" if k > 1 else "1 member" for k in n]
            counts.append(len(p))
        rec.log(f"{plane}/members", rr.Points2D.from_fields(show_labels=False), static=True)  # on hover only
        rec.send_columns(f"{plane}/members", indexes=[col],
                         columns=rr.Points2D.columns(positions=np.concatenate(pts), colors=np.concatenate(cols),
                                                     radii=np.concatenate(radii), labels=labels)
                         .partition(counts))


def _log_pareto(rec, gens, fronts, lo, hi, objective_names) -> None:
    chart = charts.Chart(*(charts.Axis(nm, *charts.padded(a, b)) for nm, a, b in zip(objective_names, lo, hi)))
    chart.log(rec, "pareto")
    col = rr.TimeColumn(GEN_TIMELINE, sequence=gens)
    pos = [chart.points(f[:, 0], f[:, 1]) if len(f) else np.zeros((0, 2)) for f in fronts]
    lines = [p[np.argsort(p[:, 0], kind="stable")] for p in pos]
    red = np.array(RED, np.uint8)
    n = sum(len(f) for f in fronts)
    rec.send_columns("pareto/front", indexes=[col],
                     columns=rr.Points2D.columns(positions=np.concatenate(pos), radii=np.full(n, POINT_R),
                                                 colors=np.tile(red, (n, 1))).partition([len(f) for f in fronts]))
    rec.send_columns("pareto/line", indexes=[col],
                     columns=rr.LineStrips2D.columns(strips=lines, colors=np.tile(red, (len(lines), 1))))


def _gene_views(genes: Sequence[str], units: Mapping[str, str] | None,
                hist: Sequence[Mapping] | None = None) -> list[rrb.TimeSeriesView]:
    """One chart of the best genes per unit, titled with the genes' names and the unit shown."""
    views = []
    for unit, group in _unit_groups(genes, units).items():
        scale, shown = DISPLAY.get(unit, (1.0, unit))
        title = f"Best {' '.join(group)}" + (f" [{shown}]" if shown else " (no unit)")
        if len(group) > 1:
            title += ": " + ", ".join(f"{g} {GENE_COLOR_NAMES[i % len(GENE_COLOR_NAMES)]}" for i, g in enumerate(group))
        paths = [_gene_path(g) for g in group]
        axis = charts.y_axis([h["best_design"][g] * scale for h in hist for g in group]) if hist else None
        kw = dict(name=title, axis_y=axis, plot_legend=HIDDEN_LEGEND, axis_x=generation_axis(hist))
        views.append(rrb.TimeSeriesView(origin=paths[0], **kw) if len(group) == 1 else
                     rrb.TimeSeriesView(origin="/best_design", contents=paths, **kw))
    return views


def generation_axis(hist: Sequence[Mapping] | None) -> rrb.TimeAxis | None:
    """The generation axis of a history's charts, on which the viewer labels at least two
    generations: its charts label only powers of ten far enough apart on screen (0-8 generations
    in a third of the window: "#0" alone), so the span is widened to the next multiple of the
    labelled step as `charts.readable_range` does for values (0-8 to 0-10). None: the viewer's own
    (it labels it, or there is no history yet, as in a live view)."""
    if not hist:
        return None
    rng = charts.readable_range(float(hist[0]["generation"]), float(hist[-1]["generation"]))
    if rng is None:
        return None
    return rrb.TimeAxis(view_range=rr.TimeRange(start=rr.TimeRangeBoundary.absolute(seq=math.floor(rng[0])),
                                                end=rr.TimeRangeBoundary.absolute(seq=math.ceil(rng[1]))))


def _gene_path(gene: str) -> str:
    return f"/best_design/{rr.escape_entity_path_part(gene)}"


BEST_TAB = "Best design"


def fitness_range(fitness: np.ndarray) -> tuple[float, float]:
    """The colour scale of the population: the live members' fitness range."""
    f = np.asarray(fitness, float)
    alive = f[np.isfinite(f) & (f > 0)]
    return (float(alive.min()), float(alive.max())) if alive.size else (0.0, 1.0)


def optimisation_tabs(genes, units, population: bool, pareto: bool, objective_names=("objective 1", "objective 2"),
                      sweep: bool = False, hist: Sequence[Mapping] | None = None, best_model=None,
                      best_eye: rrb.EyeControls3D | None = None) -> list:
    """The tabs of an optimisation recording (and of its live view): history charts, best genes,
    population planes and Pareto front on the `generation` timeline, the report, and the best
    design's run (`best_model`: its compiled MJCF). `hist` (the whole history) fixes readable y
    ranges; a sweep (one generation) opens on its planes."""
    def view(origin, name, *values, **kw):
        return rrb.TimeSeriesView(origin=origin, name=name, axis_y=charts.y_axis(*values) if hist else None,
                                  plot_legend=HIDDEN_LEGEND, axis_x=generation_axis(hist), **kw)

    col = (lambda k: [h[k] for h in hist]) if hist else (lambda k: [])
    opt_views = [rrb.Vertical(view("/fitness", "Fitness: best red, mean blue", col("best_fitness"),
                                   col("mean_fitness")),
                              view("/fitness_total", "Total fitness", col("total_fitness")),
                              view("/population", "Dead members red, evaluations (cumulative) grey", col("dead"),
                                   col("evaluations"))),
                 rrb.Vertical(*_gene_views(genes, units, hist))]
    spatial = []
    if population:
        for pair in gene_planes(len(genes)):
            title = " vs ".join(genes[g] for g in reversed(pair))
            spatial.append(rrb.Spatial2DView(origin=f"/design_space/{plane_name(genes, pair)}",
                                             name=f"Population: {title}", visual_bounds=PLANE_BOUNDS))
    if pareto:
        spatial.append(rrb.Spatial2DView(origin="/pareto", name=f"Pareto front: {objective_names[1]} vs "
                                                                f"{objective_names[0]}", visual_bounds=PLANE_BOUNDS))
    report_view = rrb.TextDocumentView(origin="/report", name="Report")
    if sweep and spatial:  # one population (a sweep): one point per chart says little, the planes say it all
        tabs = [rrb.Grid(*spatial, report_view, name="Population")]
    else:
        tabs = [rrb.Horizontal(*opt_views, *([rrb.Vertical(*spatial)] if spatial else []), name="Optimisation"),
                report_view]
    if best_model is not None or best_eye is not None:
        tabs.append(best_design_views(best_model, "best/", name=BEST_TAB, eye_controls=best_eye))
    return tabs


def optimisation_report(hist: Sequence[Mapping], units, designs: int | None = None,
                        fit_range: tuple[float, float] | None = None, best_ok: bool | None = None,
                        sweep: bool = False, timeline: str = GEN_TIMELINE, live: bool = False) -> str:
    """The report of an optimisation (or of a sweep: its one population of `designs`): the last
    generation's numbers, the best design, how the planes are coloured (`fit_range`) and where the
    best design's run is (`best_ok`: None, no run; else whether it ran ok)."""
    last, n = hist[-1], len(hist)
    gens = [int(h["generation"]) for h in hist]
    if sweep:
        report = [f"# Sweep: {designs if designs is not None else last['evaluations']} designs", "",
                  md_table({"best fitness": last["best_fitness"], "mean fitness": last["mean_fitness"],
                            "total fitness": last["total_fitness"],
                            "infeasible (dead or stepping)": last["dead"], "designs run": last["evaluations"]}), ""]
    else:
        report = [f"# Optimisation: {n} generation{'s' if n > 1 else ''} ({gens[0]} to {gens[-1]})", "",
                  md_table({"best fitness (last)": last["best_fitness"], "mean fitness (last)": last["mean_fitness"],
                            "total fitness (last)": last["total_fitness"], "dead members (last)": last["dead"],
                            "evaluations": last["evaluations"]}), ""]
    report += ["## Best design", "", md_table({label_of(k, units): v for k, v in last["best_design"].items()}), ""]
    if fit_range is not None:
        who = "designs" if sweep else "members"
        report += [f"{'Design' if sweep else 'Population'} planes: consecutive pairs of genes over the range the "
                   f"{'sweep' if sweep else 'population'} covered, coloured by fitness (viridis, {fit_range[0]:.4g} to "
                   f"{fit_range[1]:.4g}), {'infeasible designs' if sweep else 'dead members'} grey; {who} at the same "
                   "point are drawn once, larger by the square root of their number (hover for it).", ""]
    if best_ok is not None:
        report += [f"The best design's run is in the tab *{BEST_TAB}*: its charts hold the whole run on any "
                   f"timeline; the machine stands at rest on `{timeline}`: pick `{SIM_TIMELINE}` in the time "
                   "panel's timeline menu to play it." + ("" if best_ok else " It DIVERGED."), ""]
    elif live:
        report += [f"When the run ends, its best design's run fills the tab *{BEST_TAB}*.", ""]
    return "\n".join(report)


def log_history(rec, hist: Sequence[Mapping], genes, units, timeline: str = GEN_TIMELINE, steps=None) -> None:
    """The history's series on the `generation` timeline (any number of rows: a live view logs one;
    `steps`: other sequence values on another `timeline`, e.g. a sweep's number of designs)."""
    gens = np.array([int(h["generation"]) for h in hist]) if steps is None else np.asarray(steps, np.int64)

    def seq(path_, key, labels, colors):
        values = [h[key] for h in hist] if isinstance(key, str) else key
        log_series(rec, path_, gens, values, labels, colors, timeline, points=True)

    seq("fitness/best", "best_fitness", "best fitness", [(220, 60, 40)])
    seq("fitness/mean", "mean_fitness", "mean fitness", [(40, 110, 220)])
    seq("fitness_total", "total_fitness", "total fitness", [(90, 90, 90)])
    seq("population/dead", "dead", "dead members", [RED])
    seq("population/evaluations", "evaluations", "evaluations (cumulative)", [GREY])
    for group in _unit_groups(genes, units).values():
        for i, g in enumerate(group):
            scale, shown = DISPLAY.get(unit_of(g, units), (1.0, unit_of(g, units)))
            seq(_gene_path(g), [h["best_design"][g] * scale for h in hist], f"{g} [{shown}]" if shown else g,
                [GENE_COLORS[i % len(GENE_COLORS)]])


def record_optimization(path: str | Path, history, best_traj=None, best_metrics: Metrics | None = None,
                        twin=None, windows: Windows | None = None, population=None, pareto=None,
                        spawn: bool = False, objective_names: Sequence[str] = ("objective 1", "objective 2"),
                        gene_names: Sequence[str] | None = None, units: Mapping[str, str] | None = None,
                        sweep: bool = False) -> Path:
    """Write a GA run as a rerun recording (.rrd) that opens on the `generation` timeline; return its path.

    Args:
        path: the .rrd file to write (checked before any work; written atomically).
        history: list of plain dicts, one per generation, in increasing `generation` order, keys
            `generation` (int), `best_fitness`, `mean_fitness`, `total_fitness` (floats, this
            generation's population), `dead` (int, members with fitness 0: diverged or stepping),
            `evaluations` (int, cumulative simulations so far) and `best_design` (the best design
            so far: a mapping gene name -> value in SI units, or a `Design`).
        best_traj, best_metrics, twin, windows: the best design's `Trajectory`, its `Metrics`
            (computed when None), the `TwinModel` and `Windows`; with best_traj (which needs twin)
            its full simulation recording (as `record_simulation`) is added under `best/` on the
            `sim_time` timeline, in its own tab *Best design (timeline: sim_time)*.
        population: optional list, one entry per history row, of `(designs, fitness)` with
            designs an array (n, genes) in `gene_names` order (SI) and fitness an array (n,).
        pareto: optional list, one entry per history row, of arrays (n, 2): the objective values
            of that generation's Pareto front (NSGA-II).
        spawn: open the finished file in the rerun viewer.
        objective_names: names of the two Pareto objectives, for the view title.
        gene_names: the genes, in population column order (default: the keys of the first
            history row's `best_design`, in order); every best_design must hold them.
        units: optional gene name -> unit; default twin.core.design.UNITS for the paper's names, else
            no unit. Genes are charted one chart per unit, lengths (m) in mm.
        sweep: the history's one row is a sweep's designs, not a generation (its report says so).

    The first tab, *Optimisation*, charts the history and shows the population and front of
    the current generation; a sweep (or a history of one generation) opens on the tab *Population*
    instead: its planes and the report. Entities (timeline `generation`): `fitness/{best,mean}`,
    `fitness_total`, `population/{dead,evaluations}`, `best_design/<gene>` (its unit, m as mm),
    `design_space/<gene>_<gene>/members` (points in planes of consecutive gene pairs, normalised
    to the range the population covered, larger is up, viridis by fitness, dead members grey),
    `pareto/{front,line}` (normalised the same way), `report`; with best_traj everything of
    `record_simulation` under `best/` (timeline `sim_time`).
    """
    hist, genes = _check_history(history, gene_names)
    n = len(hist)
    population = _per_generation(population, n, "population")
    pareto = _per_generation(pareto, n, "pareto")
    if best_traj is not None and twin is None:
        raise InputError("record_optimization: best_traj needs twin (the TwinModel it was simulated with)")
    objective_names = tuple(objective_names)
    if len(objective_names) != 2:
        raise InputError(f"objective_names must name 2 objectives, got {len(objective_names)}")
    check = check_path(path, "recording")
    gens = np.array([int(h["generation"]) for h in hist])

    spatial = population is not None or pareto is not None
    if population is not None:
        designs, fitness = _check_population(population, len(genes))
        lo, hi = _range(np.concatenate(designs))
        fit_lo, fit_hi = fitness_range(np.concatenate(fitness))
    if pareto is not None:
        fronts = _check_pareto(pareto)
        p_lo, p_hi = _range(np.concatenate(fronts))
    model = twin.compile(best_traj.design, best_traj.machine) if best_traj is not None else None
    sweep_layout = sweep or (n == 1 and spatial)
    tabs = optimisation_tabs(genes, units, population is not None, pareto is not None, objective_names,
                             sweep=sweep_layout, hist=hist, best_model=model)

    name = (f"sweep, {len(designs[0]) if population is not None else hist[-1]['evaluations']} designs" if sweep
            else f"optimisation, {n} generation{'s' if n > 1 else ''}")
    # A sweep's designs lie on the `designs` timeline at their number (as its live view ends), not
    # on a generation: it has none.
    timeline = SWEEP_TIMELINE if sweep else GEN_TIMELINE
    steps = np.array([len(designs[0]) if population is not None else int(hist[-1]["evaluations"])]) if sweep else gens
    with RrdFile(check, "recording", rrb.Tabs(*tabs), timeline, name) as rec:
        # A sweep's one row is not charted (one point per chart says nothing), but kept to read back.
        log_history(rec, hist, genes, units, timeline, steps)
        if population is not None:
            log_population(rec, steps, genes, designs, fitness, lo, hi, fit_lo, fit_hi, units, timeline,
                           "infeasible" if sweep else "dead")
        if pareto is not None:
            _log_pareto(rec, gens, fronts, p_lo, p_hi, objective_names)
        if best_traj is not None:
            w = windows or Windows.for_profile(best_traj.profile)
            m = best_metrics if best_metrics is not None else compute_metrics(best_traj, w)
            # Its scene at rest on the generation timeline too: the tab does not look broken there.
            log_simulation(rec, twin, model, best_traj, m, w, "best/", SIM_TIMELINE, (timeline, int(steps[0])),
                            units, static_charts=True)
        report = optimisation_report(hist, units, len(designs[0]) if population is not None else None,
                                     (fit_lo, fit_hi) if population is not None else None,
                                     None if best_traj is None else best_traj.ok, sweep=sweep, timeline=timeline)
        rec.log("report", rr.TextDocument(report, media_type=rr.MediaType.MARKDOWN), static=True)
    if spawn:
        open_viewer(check)
    return check
