"""Figures of tolalloc's results: error maps, contribution charts and a study's charts.

The only module that imports matplotlib. Everything here draws results that other modules
computed; nothing is computed here that a result object does not already hold (python-control
style: compute, return a result, plot elsewhere). matplotlib is imported lazily inside the
functions and only through its object-oriented API (``matplotlib.figure.Figure`` rendered by
the Agg canvas), so pyplot's global backend and any notebook's figures are never touched.

* error maps -- :func:`map_figure`, :func:`map_plot` (an :class:`~tolalloc.maps.ErrorMap`);
* contributions -- :func:`contribution_figure`, :func:`contribution_plot`;
* studies -- :func:`study_pareto_figure`, :func:`study_heatmap_figure` (a study's records).

:func:`png_bytes` renders any of them as PNG data.
"""

from __future__ import annotations

import io
import json
import math
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np

from .files import atomic_write
from .formatting import number as num

if TYPE_CHECKING:
    from matplotlib.figure import Figure

    from .analysis import AnalysisResult
    from .maps import ErrorMap
    from .problem import Problem

__all__ = [
    "contribution_figure",
    "contribution_plot",
    "is_constant",
    "map_figure",
    "map_plot",
    "png_bytes",
    "study_heatmap_figure",
    "study_pareto_figure",
]

DPI = 110  #: Resolution of every PNG written here. [dots per inch]
PANEL_WIDTH = 4.6  #: Width of one map panel. [in]
PANEL_HEIGHT = 3.7  #: Height of one map panel. [in]
TITLE_HEIGHT = 0.75  #: Room for a figure's title. [in]

# ----------------------------------------------------------------------------- helpers


def _figure(width: float, height: float) -> Figure:
    """A new Agg-rendered figure (no pyplot, no global state)."""
    from matplotlib.figure import Figure

    return Figure(figsize=(width, height), dpi=DPI, layout="constrained")


def _plain_figure(width: float, height: float) -> Figure:
    """A new figure without a layout engine: the callers place every axes themselves (fast)."""
    from matplotlib.figure import Figure

    return Figure(figsize=(width, height), dpi=DPI)


def _rect(figure: Figure, left: float, bottom: float, width: float,
          height: float) -> tuple[float, float, float, float]:
    """An axes rectangle given in inches from the figure's lower left corner."""
    w, h = figure.get_size_inches()
    return (left / w, bottom / h, width / w, height / h)


def png_bytes(figure: Figure) -> bytes:
    """The figure as PNG data, at :data:`DPI`."""
    buffer = io.BytesIO()
    figure.savefig(buffer, format="png", dpi=DPI)
    return buffer.getvalue()



def _grid_shape(count: int, columns: int = 3) -> tuple[int, int]:
    columns = max(1, min(columns, count))
    return math.ceil(count / columns), columns


# ----------------------------------------------------------------------------- error maps


def is_constant(values: np.ndarray) -> bool:
    """Whether values are equal to 1e-9 of their magnitude (a flat map)."""
    low, high = float(np.min(values)), float(np.max(values))
    scale = max(abs(low), abs(high), 1e-300)
    return (high - low) <= 1e-9 * scale


def _distinct_formatter() -> Any:
    """Plain tick labels (no offset, no "1e-3" multiplier) with just enough significant
    digits to tell every tick apart."""
    from matplotlib import ticker

    class Distinct(ticker.Formatter):
        digits = 4

        def set_locs(self, locs: Any) -> None:
            values = [float(v) for v in locs]
            for digits in range(3, 11):
                labels = [num(v, digits) for v in values]
                if len(set(labels)) == len(labels):
                    break
            self.digits = digits

        def __call__(self, x: float, pos: Any = None) -> str:
            return num(float(x), self.digits)

    return Distinct()


@dataclass(frozen=True, eq=False)  # holds arrays: compared by identity
class _Panel:
    """One component's panel of an error map: its grid, values, extremes and colours."""

    error_map: ErrorMap
    item: Any  # a MapComponent
    mesh_x: np.ndarray
    mesh_y: np.ndarray
    low: float
    high: float
    constant: bool
    norm: Any
    cmap: str

    @classmethod
    def of(cls, error_map: ErrorMap, item: Any) -> _Panel:
        """The panel of ``item``, with the colour scale its values call for."""
        from matplotlib import colors

        mesh_x, mesh_y = np.meshgrid(error_map.x_values, error_map.y_values)
        low, high = item.min, item.max
        constant = is_constant(item.values)
        norm: Any
        if error_map.signed and low < 0 < high:  # diverging about zero
            bound = max(-low, high)
            norm = colors.TwoSlopeNorm(vcenter=0.0, vmin=-bound, vmax=bound)
            cmap = "RdBu_r"
        elif constant:
            pad = max(abs(low) * 0.05, 1e-12)
            norm = colors.Normalize(vmin=low - pad, vmax=high + pad)
            cmap = "viridis"
        else:
            norm = colors.Normalize(vmin=low, vmax=high)
            cmap = "viridis"
        return cls(error_map, item, mesh_x, mesh_y, low, high, constant, norm, cmap)

    @property
    def x(self) -> np.ndarray:
        """The horizontal variable's grid values [its unit]."""
        return self.error_map.x_values

    @property
    def y(self) -> np.ndarray:
        """The vertical variable's grid values [its unit]."""
        return self.error_map.y_values

    def formatter(self) -> Any:
        """A new value formatter (one per axis: a formatter belongs to the axis it formats)."""
        from matplotlib import ticker

        if self.constant:
            return ticker.FuncFormatter(lambda value, _: num(value, 4))
        return _distinct_formatter()

    def limit_levels(self) -> list[float]:
        """The limit's values on the map's scale: ``±limit`` for a signed scalar component."""
        item = self.item
        if item.limit is None:
            return []
        if self.error_map.signed and not item.vector:
            return [-item.limit, item.limit]
        return [item.limit]

    def where(self, i: int, k: int) -> str:
        """Grid point ``(i, k)`` as ``"(x, y)"``."""
        return f"({num(float(self.x[k]), 4)}, {num(float(self.y[i]), 4)})"


def _map_panel(figure: Figure, axes: Any, cax: Any, error_map: ErrorMap, item: Any,
               surface: bool) -> None:
    """Draw one component of ``error_map`` into ``axes`` with its colour bar in ``cax``."""
    panel = _Panel.of(error_map, item)
    if surface:
        artist = _draw_surface(axes, panel)
    else:
        artist = _draw_contours(axes, panel)
    _draw_colour_bar(figure, cax, artist, panel)
    title = f"{item.label}\n{_panel_detail(panel)}"
    if surface:  # a 3-D axes' title sits inside its (large) box: put it at the panel's top
        box = axes.get_position()
        figure.text(box.x0 + box.width / 2, box.y1, title, fontsize=8.5, ha="center", va="top")
    else:
        axes.set_title(title, fontsize=8.5, loc="center")


def _draw_surface(axes: Any, panel: _Panel) -> Any:
    """The 3-D surface with its extremes marked and the limit on the floor; returns the artist."""
    from matplotlib import ticker

    error_map, item = panel.error_map, panel.item
    x, y, z, low, high = panel.x, panel.y, item.values, panel.low, panel.high
    (i_max, k_max), (i_min, k_min) = item.argmax, item.argmin
    artist = axes.plot_surface(panel.mesh_x, panel.mesh_y, z, cmap=panel.cmap, norm=panel.norm,
                               linewidth=0, antialiased=True, rcount=60, ccount=60)
    if not panel.constant:
        axes.scatter([x[k_max]], [y[i_max]], [high], marker="^", s=50, c="red",
                     edgecolors="white", depthshade=False, zorder=10)
        axes.scatter([x[k_min]], [y[i_min]], [low], marker="v", s=50, c="blue",
                     edgecolors="white", depthshade=False, zorder=10)
    if item.limit is not None and low < item.limit < high and not panel.constant:
        # Projected onto the floor of the box, where the surface does not hide it.
        axes.contour(panel.mesh_x, panel.mesh_y, z, levels=[item.limit], colors="black",
                     linestyles="--", offset=low, zdir="z")
        axes.set_zlim(low, high)
    axes.set_xlim(x[0], x[-1])
    axes.set_ylim(y[0], y[-1])
    axes.zaxis.set_major_formatter(panel.formatter())
    axes.zaxis.set_major_locator(ticker.MaxNLocator(4, steps=[1, 2, 5, 10]))
    axes.tick_params(labelsize=7)
    axes.set_xlabel(f"{error_map.x} [{error_map.x_unit}]", fontsize=8)
    axes.set_ylabel(f"{error_map.y} [{error_map.y_unit}]", fontsize=8)
    return artist


def _draw_contours(axes: Any, panel: _Panel) -> Any:
    """Filled contours (a uniform mesh if constant), dashed limits and extremes; the artist."""
    from matplotlib import ticker

    error_map, item = panel.error_map, panel.item
    x, y, z, low, high = panel.x, panel.y, item.values, panel.low, panel.high
    mesh_x, mesh_y = panel.mesh_x, panel.mesh_y
    if panel.constant:
        artist = axes.pcolormesh(mesh_x, mesh_y, z, cmap=panel.cmap, norm=panel.norm,
                                 shading="auto")
        axes.text(0.5, 0.5, f"constant\n{num(high, 4)} {item.unit}", transform=axes.transAxes,
                  ha="center", va="center", fontsize=10,
                  bbox={"boxstyle": "round", "facecolor": "white", "alpha": 0.85})
    else:
        levels = ticker.MaxNLocator(nbins=16).tick_values(low, high)
        artist = axes.contourf(mesh_x, mesh_y, z, levels=levels, cmap=panel.cmap,
                               norm=panel.norm, extend="neither")
    inside = [v for v in panel.limit_levels() if low < v < high]
    if inside and not panel.constant:
        lines = axes.contour(mesh_x, mesh_y, z, levels=sorted(inside), colors="black",
                             linestyles="--", linewidths=1.4)
        axes.clabel(lines, fmt=lambda v: f"limit {num(v, 3)}", fontsize=7)
    if not panel.constant:
        (i_max, k_max), (i_min, k_min) = item.argmax, item.argmin
        for k, i, marker, colour in ((k_max, i_max, "^", "red"), (k_min, i_min, "v", "blue")):
            axes.plot([x[k]], [y[i]], marker=marker, markersize=9, color=colour,
                      markeredgecolor="white", markeredgewidth=1.2, linestyle="none",
                      clip_on=False, zorder=10)
    axes.set_xlabel(f"{error_map.x} [{error_map.x_unit}]", fontsize=9)
    axes.set_ylabel(f"{error_map.y} [{error_map.y_unit}]", fontsize=9)
    axes.tick_params(labelsize=8)
    axes.set_xlim(x[0], x[-1])
    axes.set_ylim(y[0], y[-1])
    return artist


def _draw_colour_bar(figure: Figure, cax: Any, artist: Any, panel: _Panel) -> None:
    """The panel's colour bar in ``cax``, in the component's unit, with the limits dashed."""
    item = panel.item
    colour_bar = figure.colorbar(artist, cax=cax, format=panel.formatter())
    colour_bar.set_label(f"{item.label} [{item.unit}]", fontsize=8)
    colour_bar.ax.tick_params(labelsize=7)
    if panel.constant:
        colour_bar.set_ticks([panel.high])
    if item.limit is not None and not panel.constant:
        for v in panel.limit_levels():
            if panel.low < v < panel.high:
                colour_bar.ax.axhline(v, color="black", linestyle="--", linewidth=1.2)


def _panel_detail(panel: _Panel) -> str:
    """The title's second part: the extremes (or the constant value) and the limit's state."""
    item, low, high = panel.item, panel.low, panel.high
    (i_max, k_max), (i_min, k_min) = item.argmax, item.argmin
    detail = (f"▲ max {num(high, 4)} at {panel.where(i_max, k_max)}   "
              f"▼ min {num(low, 4)} at {panel.where(i_min, k_min)}")
    if panel.constant:
        detail = f"constant over the map: {num(high, 4)} {item.unit}"
    if item.limit is not None:
        reference = max(abs(low), abs(high)) if panel.error_map.signed else high
        state = ("exceeded" if reference > item.limit else "not reached")
        if any(low < v < high for v in panel.limit_levels()) and not panel.constant:
            state = "dashed line"
        detail += f"\nlimit {num(item.limit, 4)} {item.unit} ({state})"
    return detail


def map_figure(error_map: ErrorMap, *, surface: bool = False, columns: int = 3) -> Figure:
    """The figure of an error map: one panel per component, in a grid.

    Filled contours (or 3-D surfaces), axes labelled with units, one colour bar per panel in
    the component's unit, the largest (▲) and smallest (▼) values marked, and the component's
    worst-case limit drawn as a dashed contour line (and on the colour bar) where it falls
    inside the values. A constant component is drawn as a uniform panel with its value.
    """
    count = len(error_map.components)
    if count == 0:
        raise ValueError("the error map has no components")
    rows, columns = _grid_shape(count, columns)
    figure = _plain_figure(columns * PANEL_WIDTH, rows * PANEL_HEIGHT + TITLE_HEIGHT)
    kind = "Signed error J·Δ (every deviation at +tolerance)" if error_map.signed else \
        "Worst-case error over the tolerance box"
    problem = error_map.problem
    fixed = ", ".join(
        f"{name}={num(value, 4)} {problem.units.unit(problem.parameter(name).quantity)}"
        for name, value in error_map.fixed.items()
    )
    subtitle = f"tolerances: {error_map.tolerance_source}"
    if fixed:
        subtitle += f"; fixed: {fixed}"
    figure.suptitle(f"{error_map.problem.name}: {kind} over ({error_map.x}, {error_map.y})\n"
                    f"{subtitle}", fontsize=11, y=1 - 0.08 / figure.get_size_inches()[1],
                    va="top")
    for index, item in enumerate(error_map.components):
        row, column = divmod(index, columns)
        left = column * PANEL_WIDTH
        bottom = (rows - 1 - row) * PANEL_HEIGHT
        bar = _rect(figure, left + PANEL_WIDTH - 1.18, bottom + 0.55, 0.14,
                    PANEL_HEIGHT - 0.55 - 0.78)
        if surface:
            axes = figure.add_axes(_rect(figure, left + 0.05, bottom, PANEL_WIDTH - 1.3,
                                         PANEL_HEIGHT - 0.05), projection="3d")
            axes.set_box_aspect(None, zoom=0.82)  # type: ignore[call-arg]
        else:
            axes = figure.add_axes(_rect(figure, left + 0.72, bottom + 0.55,
                                         PANEL_WIDTH - 0.72 - 1.32, PANEL_HEIGHT - 0.55 - 0.78))
        _map_panel(figure, axes, figure.add_axes(bar), error_map, item, surface)
    return figure


def map_plot(error_map: ErrorMap, path: str | Path, *, surface: bool = False,
             columns: int = 3) -> Path:
    """Write :func:`map_figure` as a PNG (atomically); sets ``error_map.png``; returns the path."""
    path = Path(path)
    atomic_write(path, png_bytes(map_figure(error_map, surface=surface, columns=columns)))
    error_map.png = str(path)
    return path


# ----------------------------------------------------------------------------- contributions


@dataclass
class _Shares:
    label: str
    method: str
    unit: str
    limit: float | None
    baseline: tuple[float, dict[str, float]] | None  # (worst case, {param: share})
    allocated: tuple[float, dict[str, float]] | None


def _shares(problem: Problem, baseline: AnalysisResult | None, allocation: Any) -> list[_Shares]:
    names = [p.name for p in problem.toleranced_parameters]
    units = problem.units
    out = []
    for index, requirement in enumerate(problem.requirements):
        base = None
        if baseline is not None:
            for result in baseline.results:
                if result.requirement == index:
                    base = (units.from_internal(result.worst_case, requirement.quantity),
                            dict(zip(names, map(float, result.contributions), strict=True)))
                    break
        allocated = None
        if allocation is not None:
            outcome = allocation.requirements[index]
            allocated = (units.from_internal(outcome.result.worst_case, requirement.quantity),
                         dict(zip(names, map(float, outcome.result.contributions), strict=True)))
        out.append(_Shares(
            label=f"{requirement.output}.{requirement.component}",
            method=requirement.method,
            unit=units.unit(requirement.quantity),
            limit=units.from_internal(requirement.limit, requirement.quantity),
            baseline=base,
            allocated=allocated,
        ))
    return out


def contribution_figure(problem: Problem, baseline: AnalysisResult | None = None,
                        allocation: Any = None, *, columns: int = 3) -> Figure:
    """Each parameter's share of every requirement's worst case at its binding pose.

    One horizontal bar chart per requirement: a bar per toleranced parameter, baseline and
    allocated side by side (either may be None). The legend gives each worst case.
    """
    if baseline is None and allocation is None:
        raise ValueError("give a baseline analysis, an allocation or both")
    items = _shares(problem, baseline, allocation)
    if not items:
        raise ValueError("the problem has no requirements")
    names = [p.name for p in problem.toleranced_parameters]
    rows, columns = _grid_shape(len(items), columns)
    height_per = max(2.6, 0.28 * len(names) + 1.4)
    width_per = 4.3
    margin = 0.25 + 0.075 * max(len(n) for n in names)
    figure = _plain_figure(columns * width_per, rows * height_per + 0.5)
    figure.suptitle(f"{problem.name}: share of each tolerance in each requirement's worst case "
                    "(at its worst pose)", fontsize=11,
                    y=1 - 0.08 / figure.get_size_inches()[1], va="top")
    position = np.arange(len(names))
    width = 0.4
    for index, item in enumerate(items):
        row, column = divmod(index, columns)
        axes = figure.add_axes(_rect(figure, column * width_per + margin,
                                     (rows - 1 - row) * height_per + 0.5,
                                     width_per - margin - 0.2, height_per - 0.5 - 0.35))
        series = [("baseline", item.baseline, "#9aa5b1", -width / 2),
                  ("allocated", item.allocated, "#1f77b4", width / 2)]
        shown = [s for s in series if s[1] is not None]
        if len(shown) == 1:
            shown = [(shown[0][0], shown[0][1], shown[0][2], 0.0)]
        for label, data, colour, offset in shown:
            assert data is not None
            worst, shares = data
            axes.barh(position + offset, [100 * shares[n] for n in names],
                      height=width if len(shown) > 1 else 0.6, color=colour,
                      label=f"{label}: {num(worst, 4)} {item.unit}")
        axes.set_yticks(position, names, fontsize=8)
        axes.invert_yaxis()
        axes.set_xlim(0, 100)
        axes.set_xlabel("share of the worst case [%]", fontsize=8)
        axes.tick_params(axis="x", labelsize=7)
        axes.grid(axis="x", alpha=0.3)
        limit = "" if item.limit is None else f" ≤ {num(item.limit, 4)} {item.unit}"
        axes.set_title(f"{item.label}{limit} ({item.method})", fontsize=9)
        axes.legend(fontsize=7, loc="lower right", framealpha=0.9)
    return figure


def contribution_plot(problem: Problem, path: str | Path, *,
                      baseline: AnalysisResult | None = None, allocation: Any = None,
                      columns: int = 3) -> Path:
    """Write :func:`contribution_figure` as a PNG (atomically); returns the path."""
    path = Path(path)
    atomic_write(path, png_bytes(contribution_figure(problem, baseline, allocation,
                                                      columns=columns)))
    return path


# --- study figures
# Figures of a study (tolalloc.studies): the records are the journal's case dicts
# ({"values": {KEY: value}, "status": ..., "total_cost": ...}); nothing is computed here beyond
# grouping them for drawing.


def _study_numeric(values: Sequence[Any]) -> bool:
    return all(isinstance(v, int | float) and not isinstance(v, bool) for v in values)


def _study_label(value: Any) -> str:
    if isinstance(value, float):
        return num(value, 6)
    return json.dumps(value) if isinstance(value, list | dict) else str(value)


def _study_axis_values(rows: Sequence[dict[str, Any]], key: str) -> list[Any]:
    seen: list[Any] = []
    for row in rows:
        value = row["values"].get(key)
        if value not in seen:
            seen.append(value)
    return sorted(seen) if _study_numeric(seen) else seen


def _study_short(key: str) -> str:
    """A key for a legend: its last two parts (``axis.limit``, ``joint.span``)."""
    parts = key.split(".")
    return ".".join(parts[-2:]) if len(parts) > 2 else key


def _study_cost(row: dict[str, Any]) -> float:
    cost = row.get("total_cost")
    return float(cost) if row.get("status") == "optimal" and cost is not None else math.nan


def study_pareto_figure(rows: Sequence[dict[str, Any]], keys: Sequence[str], *,
                        title: str = "") -> Figure:
    """Total cost against each swept key: one panel per key, one line per value of the others.

    With many combinations of the other keys (more than 8) the panel shows every case as a
    point and the front (the least cost at each value) as a line. Infeasible and failed cases
    are marked by a red x at the top of their column.
    """
    count = max(1, len(keys))
    figure = _figure(PANEL_WIDTH * min(count, 3) + 0.4,
                     PANEL_HEIGHT * math.ceil(count / 3) + TITLE_HEIGHT)
    axes_list = figure.subplots(math.ceil(count / 3), min(count, 3), squeeze=False).ravel()
    for axes in axes_list[count:]:
        axes.set_visible(False)
    for axes, key in zip(axes_list, keys, strict=False):
        xs = _study_axis_values(rows, key)
        numeric = _study_numeric(xs)

        def position(value: Any, xs: list[Any] = xs, numeric: bool = numeric) -> float:
            return float(value) if numeric else float(xs.index(value))

        others = [k for k in keys if k != key]
        groups: dict[tuple[str, ...], list[dict[str, Any]]] = {}
        for row in rows:
            label = tuple(_study_label(row["values"].get(k)) for k in others)
            groups.setdefault(label, []).append(row)
        if len(groups) <= 8:
            for label, members in groups.items():
                members = sorted(members, key=lambda r: position(r["values"].get(key)))
                name = ", ".join(f"{_study_short(k)}={v}" for k, v in zip(others, label,
                                                                           strict=True))
                axes.plot([position(r["values"].get(key)) for r in members],
                          [_study_cost(r) for r in members], marker="o", markersize=4,
                          label=name or "total cost")
        else:
            axes.plot([position(r["values"].get(key)) for r in rows],
                      [_study_cost(r) for r in rows], linestyle="none", marker=".",
                      color="0.6", label="cases")
            front = []
            for x in xs:
                costs = [_study_cost(r) for r in rows if r["values"].get(key) == x]
                finite = [c for c in costs if math.isfinite(c)]
                front.append(min(finite) if finite else math.nan)
            axes.plot([position(x) for x in xs], front, marker="o", color="C0",
                      label="least cost (front)")
        failed = [r for r in rows if r.get("status") != "optimal"]
        if failed:
            axes.plot([position(r["values"].get(key)) for r in failed], [0.97] * len(failed),
                      linestyle="none", marker="x", color="red",
                      transform=axes.get_xaxis_transform(), label="infeasible / error")
        if not numeric:
            axes.set_xticks(range(len(xs)), [_study_label(x) for x in xs],
                            rotation=30 if len(xs) > 4 else 0)
        axes.set_xlabel(key)
        axes.set_ylabel("total cost")
        axes.grid(True, alpha=0.3)
        axes.legend(fontsize="small")
    figure.suptitle(f"{title}: total cost against the swept values" if title
                    else "Total cost against the swept values")
    return figure



def study_heatmap_figure(rows: Sequence[dict[str, Any]], keys: Sequence[str], *,
                         title: str = "") -> Figure:
    """Total cost over a pair of swept keys (``keys[1]`` across, ``keys[0]`` up)."""
    from matplotlib import colormaps

    y_key, x_key = keys[0], keys[1]
    ys, xs = _study_axis_values(rows, y_key), _study_axis_values(rows, x_key)
    grid = np.full((len(ys), len(xs)), np.nan)
    status: dict[tuple[int, int], str] = {}
    for row in rows:
        i, j = ys.index(row["values"].get(y_key)), xs.index(row["values"].get(x_key))
        grid[i, j] = _study_cost(row)
        status[i, j] = str(row.get("status"))
    figure = _figure(max(PANEL_WIDTH, 0.7 * len(xs) + 2.4),
                     max(PANEL_HEIGHT, 0.45 * len(ys) + 1.8) + TITLE_HEIGHT)
    axes = figure.subplots()
    cmap = colormaps["viridis"].with_extremes(bad="0.85")
    image = axes.imshow(np.ma.masked_invalid(grid), origin="lower", aspect="auto", cmap=cmap)
    figure.colorbar(image, ax=axes, label="total cost")
    if len(xs) * len(ys) <= 400:
        finite = grid[np.isfinite(grid)]
        middle = float(np.mean([finite.min(), finite.max()])) if finite.size else 0.0
        for (i, j), text in status.items():
            value = grid[i, j]
            label = (num(float(value), 4) if math.isfinite(value)
                     else {"infeasible": "infeas."}.get(text, text))
            colour = "white" if math.isfinite(value) and value < middle else "black"
            axes.text(j, i, label, ha="center", va="center", fontsize="x-small", color=colour)
    axes.set_xticks(range(len(xs)), [_study_label(x) for x in xs],
                    rotation=30 if len(xs) > 6 else 0)
    axes.set_yticks(range(len(ys)), [_study_label(y) for y in ys])
    axes.set_xlabel(x_key)
    axes.set_ylabel(y_key)
    figure.suptitle(f"{title}: total cost" if title else "Total cost")
    return figure
