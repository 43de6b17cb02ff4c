"""Figures and reports: the only module that imports matplotlib.

Everything here draws or writes results that other modules computed; nothing is computed here
that a result object does not already hold (python-control style: compute, return a result,
plot elsewhere). matplotlib is imported lazily inside the functions and only through its
object-oriented API (``matplotlib.figure.Figure`` rendered by the Agg canvas), so pyplot's
global backend and any notebook's figures are never touched.

Sections of this module (each a ``# ---`` block, in this order):

* helpers -- lazy matplotlib import, atomic writes, number formatting;
* error maps -- :func:`map_figure`, :func:`map_plot` (an :class:`~tolalloc.maps.ErrorMap`);
* contributions -- :func:`contribution_figure`, :func:`contribution_plot`;
* report -- :func:`write_report`: analysis, allocation, verification and maps in one Markdown
  (or self-contained HTML) document, with the JSON documents it used beside it.

Further figure families (for example the studies' figures) are appended as their own
``# --- NAME`` sections after the report section.
"""

from __future__ import annotations

import base64
import hashlib
import html
import io
import json
import math
import os
import re
import tempfile
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from datetime import UTC, datetime
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np

if TYPE_CHECKING:
    from matplotlib.figure import Figure

    from .analysis import AnalysisResult
    from .maps import ErrorMap
    from .problem import Problem

__all__ = [
    "ReportResult",
    "contribution_figure",
    "contribution_plot",
    "map_figure",
    "map_plot",
    "write_report",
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


def _png_bytes(figure: Figure) -> bytes:
    buffer = io.BytesIO()
    figure.savefig(buffer, format="png", dpi=DPI)
    return buffer.getvalue()


def atomic_write(path: str | Path, data: bytes | str) -> Path:
    """Write a file atomically: a temporary file in the same directory, then ``os.replace``."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    payload = data.encode("utf-8") if isinstance(data, str) else data
    handle, temporary = tempfile.mkstemp(prefix=f".{path.name}.", suffix=".tmp", dir=path.parent)
    try:
        with os.fdopen(handle, "wb") as stream:
            stream.write(payload)
        os.chmod(temporary, 0o666 & ~_umask())  # mkstemp's 0600 -> what open() would give
        os.replace(temporary, path)
    except BaseException:
        Path(temporary).unlink(missing_ok=True)
        raise
    return path


def _umask() -> int:
    mask = os.umask(0)
    os.umask(mask)
    return mask


def num(value: float | None, digits: int = 6) -> str:
    """A number for a report table: ``digits`` significant digits, '-' for None."""
    if value is None:
        return "-"
    if isinstance(value, float) and not math.isfinite(value):
        return str(value)
    if value == 0 or abs(value) < 1e-13:
        return "0"
    return f"{value:.{digits}g}"


def _pose_text(pose: dict[str, float], digits: int = 4) -> str:
    return ", ".join(f"{k}={num(v, digits)}" for k, v in pose.items()) or "-"


def _grid_shape(count: int, columns: int = 3) -> tuple[int, int]:
    columns = max(1, min(columns, count))
    return math.ceil(count / columns), columns


# ----------------------------------------------------------------------------- error maps


def _is_constant(values: np.ndarray) -> bool:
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


def _map_panel(figure: Figure, axes: Any, cax: Any, error_map: ErrorMap, item: Any,
               surface: bool) -> None:
    from matplotlib import colors, ticker

    x, y = error_map.x_values, error_map.y_values
    mesh_x, mesh_y = np.meshgrid(x, y)
    z = item.values
    low, high = item.min, item.max
    constant = _is_constant(z)
    diverging = error_map.signed and low < 0 < high
    if diverging:
        bound = max(-low, high)
        norm: Any = colors.TwoSlopeNorm(vcenter=0.0, vmin=-bound, vmax=bound)
        cmap = "RdBu_r"
    elif constant:
        pad = max(abs(low) * 0.05, 1e-12)
        norm = colors.Normalize(vmin=low - pad, vmax=high + pad)
        cmap = "viridis"
    else:
        norm = colors.Normalize(vmin=low, vmax=high)
        cmap = "viridis"
    def formatter() -> Any:  # one per axis: a formatter belongs to the axis it formats
        if constant:
            return ticker.FuncFormatter(lambda value, _: num(value, 4))
        return _distinct_formatter()

    (i_max, k_max), (i_min, k_min) = item.argmax, item.argmin
    if surface:
        artist = axes.plot_surface(mesh_x, mesh_y, z, cmap=cmap, norm=norm, linewidth=0,
                                   antialiased=True, rcount=60, ccount=60)
        if not constant:
            axes.scatter([x[k_max]], [y[i_max]], [high], marker="^", s=50, c="red",
                         edgecolors="white", depthshade=False, zorder=10)
            axes.scatter([x[k_min]], [y[i_min]], [low], marker="v", s=50, c="blue",
                         edgecolors="white", depthshade=False, zorder=10)
        if item.limit is not None and low < item.limit < high and not constant:
            # Projected onto the floor of the box, where the surface does not hide it.
            axes.contour(mesh_x, mesh_y, z, levels=[item.limit], colors="black",
                         linestyles="--", offset=low, zdir="z")
            axes.set_zlim(low, high)
        axes.set_xlim(x[0], x[-1])
        axes.set_ylim(y[0], y[-1])
        axes.zaxis.set_major_formatter(formatter())
        axes.zaxis.set_major_locator(ticker.MaxNLocator(4, steps=[1, 2, 5, 10]))
        axes.tick_params(labelsize=7)
        axes.set_xlabel(f"{error_map.x} [{error_map.x_unit}]", fontsize=8)
        axes.set_ylabel(f"{error_map.y} [{error_map.y_unit}]", fontsize=8)
    else:
        if constant:
            artist = axes.pcolormesh(mesh_x, mesh_y, z, cmap=cmap, norm=norm, shading="auto")
            axes.text(0.5, 0.5, f"constant\n{num(high, 4)} {item.unit}", transform=axes.transAxes,
                      ha="center", va="center", fontsize=10,
                      bbox={"boxstyle": "round", "facecolor": "white", "alpha": 0.85})
        else:
            levels = ticker.MaxNLocator(nbins=16).tick_values(low, high)
            artist = axes.contourf(mesh_x, mesh_y, z, levels=levels, cmap=cmap, norm=norm,
                                   extend="neither")
        limits = [] if item.limit is None else [item.limit]
        if error_map.signed and not item.vector and item.limit is not None:
            limits = [-item.limit, item.limit]
        inside = [v for v in limits if low < v < high]
        if inside and not constant:
            lines = axes.contour(mesh_x, mesh_y, z, levels=sorted(inside), colors="black",
                                 linestyles="--", linewidths=1.4)
            axes.clabel(lines, fmt=lambda v: f"limit {num(v, 3)}", fontsize=7)
        for k, i, marker, colour in ((k_max, i_max, "^", "red"), (k_min, i_min, "v", "blue")):
            if constant:
                break
            axes.plot([x[k]], [y[i]], marker=marker, markersize=9, color=colour,
                      markeredgecolor="white", markeredgewidth=1.2, linestyle="none",
                      clip_on=False, zorder=10)
        axes.set_xlabel(f"{error_map.x} [{error_map.x_unit}]", fontsize=9)
        axes.set_ylabel(f"{error_map.y} [{error_map.y_unit}]", fontsize=9)
        axes.tick_params(labelsize=8)
        axes.set_xlim(x[0], x[-1])
        axes.set_ylim(y[0], y[-1])
    colour_bar = figure.colorbar(artist, cax=cax, format=formatter())
    colour_bar.set_label(f"{item.label} [{item.unit}]", fontsize=8)
    colour_bar.ax.tick_params(labelsize=7)
    if constant:
        colour_bar.set_ticks([high])
    if item.limit is not None and not constant:
        for v in ([item.limit] if item.vector or not error_map.signed
                  else [-item.limit, item.limit]):
            if low < v < high:
                colour_bar.ax.axhline(v, color="black", linestyle="--", linewidth=1.2)

    def where(i: int, k: int) -> str:
        return f"({num(float(x[k]), 4)}, {num(float(y[i]), 4)})"

    detail = (f"▲ max {num(high, 4)} at {where(i_max, k_max)}   "
              f"▼ min {num(low, 4)} at {where(i_min, k_min)}")
    if constant:
        detail = f"constant over the map: {num(high, 4)} {item.unit}"
    if item.limit is not None:
        reference = max(abs(low), abs(high)) if error_map.signed else high
        state = ("exceeded" if reference > item.limit else "not reached")
        if any(low < v < high for v in ([item.limit] if item.vector or not error_map.signed
                                        else [-item.limit, item.limit])) and not constant:
            state = "dashed line"
        detail += f"\nlimit {num(item.limit, 4)} {item.unit} ({state})"
    if surface:  # a 3-D axes' title sits inside its (large) box: put it at the panel's top
        box = axes.get_position()
        figure.text(box.x0 + box.width / 2, box.y1, f"{item.label}\n{detail}", fontsize=8.5,
                    ha="center", va="top")
    else:
        axes.set_title(f"{item.label}\n{detail}", fontsize=8.5, loc="center")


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
    atomic_write(path, _png_bytes(map_figure(error_map, surface=surface, columns=columns)))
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
    atomic_write(path, _png_bytes(contribution_figure(problem, baseline, allocation,
                                                      columns=columns)))
    return path


# ----------------------------------------------------------------------------- report


@dataclass
class ReportResult:
    """Result of :func:`write_report`."""

    out: Path  #: The report's directory.
    report: Path  #: The report file (report.md or report.html).
    files: list[Path] = field(default_factory=list)  #: Every file written, report included.
    documents: dict[str, Any] = field(default_factory=dict, repr=False)  #: The JSON written.
    analysis: Any = field(default=None, repr=False)  #: The baseline AnalysisResult.
    allocation: Any = field(default=None, repr=False)  #: The AllocationResult (None: none).
    verification: Any = field(default=None, repr=False)  #: The VerifyResult (None: none).
    maps: list[Any] = field(default_factory=list, repr=False)  #: The ErrorMaps drawn.

    def to_dict(self) -> dict[str, Any]:
        return {"out": str(self.out), "report": str(self.report),
                "files": [str(f) for f in self.files]}


def slug(text: str) -> str:
    """A file-name slug: lower case letters, digits and underscores."""
    value = re.sub(r"[^a-z0-9]+", "_", text.lower()).strip("_")
    return value or "problem"


def default_report_dir(problem: Problem) -> Path:
    """``reports/<slug>``: the problem file's stem, or the problem's name for a string."""
    source = problem.source
    if source and not source.startswith("<"):
        return Path("reports") / slug(Path(source).stem)
    return Path("reports") / slug(problem.name)


def source_text(problem: Problem) -> str:
    """The problem's file for a reader: the built-in one by name, others relative to the cwd."""
    from .problem import builtin_problem_path

    source = problem.source
    if not source or source.startswith("<"):
        return source or "<string>"
    path = Path(source)
    try:
        if path.resolve() == builtin_problem_path().resolve():
            return f"{path.name} (built into tolalloc)"
        return str(path.resolve().relative_to(Path.cwd().resolve()))
    except (OSError, ValueError):
        return str(path)


def problem_sha256(problem: Problem) -> tuple[str, str]:
    """SHA-256 of the problem file (or of its parsed data when it came from a string)."""
    source = problem.source
    if source and not source.startswith("<") and Path(source).is_file():
        return hashlib.sha256(Path(source).read_bytes()).hexdigest(), "file"
    text = json.dumps(problem.data, sort_keys=True, default=str)
    return hashlib.sha256(text.encode("utf-8")).hexdigest(), "parsed data"


def versions() -> dict[str, str]:
    """Versions of tolalloc and of the numerical libraries that produced the numbers."""
    import platform
    from importlib import metadata

    from . import __version__

    out = {"tolalloc": __version__}
    for name, package in (("CasADi", "casadi"), ("cvxpy", "cvxpy"), ("Clarabel", "clarabel"),
                          ("HiGHS (highspy)", "highspy"), ("NumPy", "numpy"),
                          ("SciPy", "scipy"), ("matplotlib", "matplotlib")):
        try:
            out[name] = metadata.version(package)
        except metadata.PackageNotFoundError:
            out[name] = "not installed"
    out["Python"] = platform.python_version()
    return out


# A report is a list of blocks, rendered to Markdown or HTML.
Block = tuple[str, Any]


def _inline_html(text: str) -> str:
    escaped = html.escape(text, quote=False)
    escaped = re.sub(r"`([^`]+)`", r"<code>\1</code>", escaped)
    return re.sub(r"\*\*([^*]+)\*\*", r"<b>\1</b>", escaped)


def _render_markdown(blocks: Sequence[Block]) -> str:
    lines: list[str] = []
    for kind, value in blocks:
        if kind == "h":
            level, text = value
            lines += ["#" * level + " " + text, ""]
        elif kind == "p":
            lines += [value, ""]
        elif kind == "list":
            lines += [f"- {item}" for item in value] + [""]
        elif kind == "code":
            lines += ["```text", value.rstrip("\n"), "```", ""]
        elif kind == "table":
            header, rows, right = value
            lines.append("| " + " | ".join(header) + " |")
            lines.append("|" + "|".join("---:" if c in right else "---" for c in header) + "|")
            for row in rows:
                lines.append("| " + " | ".join(str(c).replace("|", "\\|") for c in row) + " |")
            lines.append("")
        elif kind == "figure":
            name, caption, _ = value
            lines += [f"![{caption}]({name})", "", f"*{caption}*", ""]
    return "\n".join(lines).rstrip() + "\n"


_CSS = """
body { font-family: system-ui, -apple-system, "Segoe UI", sans-serif; max-width: 72rem;
       margin: 2rem auto; padding: 0 1rem; color: #1b1f24; line-height: 1.45; }
table { border-collapse: collapse; margin: 0.5rem 0 1.2rem; font-size: 0.9rem; }
th, td { border: 1px solid #c9d1d9; padding: 0.25rem 0.55rem; }
th { background: #f0f3f6; }
td.r, th.r { text-align: right; font-variant-numeric: tabular-nums; }
code, pre { background: #f6f8fa; font-size: 0.88rem; }
pre { padding: 0.6rem; overflow-x: auto; }
figure { margin: 1rem 0; } figure img { max-width: 100%; }
figcaption { font-style: italic; font-size: 0.9rem; }
"""


def _render_html(title: str, blocks: Sequence[Block]) -> str:
    parts = ["<!DOCTYPE html>", '<html lang="en"><head><meta charset="utf-8">',
             f"<title>{html.escape(title)}</title>", f"<style>{_CSS}</style></head><body>"]
    for kind, value in blocks:
        if kind == "h":
            level, text = value
            parts.append(f"<h{level}>{_inline_html(text)}</h{level}>")
        elif kind == "p":
            parts.append(f"<p>{_inline_html(value)}</p>")
        elif kind == "list":
            parts.append("<ul>" + "".join(f"<li>{_inline_html(i)}</li>" for i in value)
                         + "</ul>")
        elif kind == "code":
            parts.append(f"<pre>{html.escape(value)}</pre>")
        elif kind == "table":
            header, rows, right = value
            cls = [' class="r"' if c in right else "" for c in header]
            parts.append("<table><thead><tr>" + "".join(
                f"<th{k}>{_inline_html(c)}</th>" for c, k in zip(header, cls, strict=True))
                + "</tr></thead><tbody>")
            for row in rows:
                parts.append("<tr>" + "".join(
                    f"<td{k}>{_inline_html(str(c))}</td>" for c, k in zip(row, cls, strict=True))
                    + "</tr>")
            parts.append("</tbody></table>")
        elif kind == "figure":
            _, caption, data = value
            encoded = base64.b64encode(data).decode("ascii")
            parts.append(f'<figure><img alt="{html.escape(caption)}" '
                         f'src="data:image/png;base64,{encoded}">'
                         f"<figcaption>{_inline_html(caption)}</figcaption></figure>")
    parts.append("</body></html>")
    return "\n".join(parts) + "\n"


def _unit_of(problem: Problem, quantity: str) -> str:
    return problem.units.unit(quantity)  # type: ignore[arg-type]


def report_map_pairs(problem: Problem) -> dict[str, Any]:
    """The (x, y) pairs of the report's maps.

    ``"requirements"``: a list of ``((x, y), outputs)`` for the worst-case maps of the required
    outputs. The required components' relative variation (range / largest value) is measured
    on a coarse grid of every pair of motion variables; pairs are then chosen greedily, each
    the one over which the components not yet shown vary most, until every component that
    varies over some pair is shown (at most three pairs). Each map holds the outputs with a
    component varying over its pair. ``"twist"``: the first two motion variables (``la``,
    ``lb`` when the problem has them: the paper's Fig. 4), for the signed maps of the twist
    outputs. Empty / None where the problem has fewer than two motion variables.
    """
    motion = [p.name for p in problem.motion_parameters]
    if len(motion) < 2:
        return {"requirements": [], "twist": None}
    twist = ("la", "lb") if {"la", "lb"} <= set(motion) else (motion[0], motion[1])
    from .maps import default_outputs, error_map

    outputs = default_outputs(problem)
    variation: dict[tuple[str, str], dict[str, float]] = {}
    owner: dict[str, str] = {}
    for a in range(len(motion)):
        for b in range(a + 1, len(motion)):
            coarse = error_map(problem, motion[a], motion[b], output=outputs, resolution=9)
            scores = {}
            for item in coarse.components:
                top = max(abs(item.max), abs(item.min), 1e-300)
                scores[item.label] = (item.max - item.min) / top
                owner[item.label] = item.output
            variation[motion[a], motion[b]] = scores
    varies = 1e-6
    pending = {label for scores in variation.values() for label, v in scores.items()
               if v > varies}
    chosen: list[tuple[tuple[str, str], list[str]]] = []
    while pending and len(chosen) < 3:
        pair = max(variation, key=lambda key: sum(variation[key][c] for c in pending))
        shown = {c for c, v in variation[pair].items() if v > varies}
        if not shown & pending:
            break
        names = [o for o in outputs if any(owner[c] == o for c in shown)]
        chosen.append((pair, names))
        pending -= shown
    if not chosen:
        chosen = [((motion[0], motion[1]), outputs)]
    return {"requirements": chosen, "twist": twist}


def write_report(
    problem: Problem,
    out_dir: str | Path | None = None,
    *,
    format: str = "md",
    seed: int = 0,
    samples: int | None = None,
    mode: str = "exact",
    resolution: int = 81,
    progress: Callable[[str], None] | None = None,
    analysis: AnalysisResult | None = None,
    allocation: Any = None,
    verification: Any = None,
) -> ReportResult:
    """Analyse, allocate, verify and map a problem; write the report with its figures.

    Parameters
    ----------
    out_dir
        Directory of the report (created); default :func:`default_report_dir`,
        ``reports/<problem file stem>/``.
    format
        ``"md"``: ``report.md`` with the PNG figures beside it; ``"html"``: one self-contained
        ``report.html`` (figures embedded as base64 PNG).
    seed, samples
        Of the Monte Carlo verification (``samples`` None: :func:`tolalloc.verify.verify`'s
        default).
    mode
        Allocation mode, ``"exact"`` or ``"relaxed"``.
    resolution
        Grid points per variable of the maps.
    progress
        Called with a short message before each stage.
    analysis, allocation, verification
        Results already computed for this problem (:func:`~tolalloc.analysis.analyze` of the
        baseline, :func:`~tolalloc.allocation.allocate`, :func:`~tolalloc.verify.verify` of
        the allocation); each one left out is computed here.

    Every file is written atomically; the JSON documents used (``analyze.json``,
    ``allocate.json``, ``verify.json``, ``maps.json``) are written beside the report.
    """
    from .analysis import analyze
    from .errors import InfeasibleError, ProblemError
    from .maps import error_map

    if format not in ("md", "html"):
        raise ProblemError("unknown report format", key="--format", found=format,
                           expected='"md" or "html"')
    say = progress or (lambda message: None)
    out = Path(out_dir) if out_dir is not None else default_report_dir(problem)
    out.mkdir(parents=True, exist_ok=True)
    files: list[Path] = []
    figures: list[tuple[str, bytes]] = []  # (file name, PNG)
    documents: dict[str, Any] = {}
    units = problem.units
    names = [p.name for p in problem.toleranced_parameters]

    baseline = analysis
    if baseline is None:
        say("analysing the baseline")
        baseline = analyze(problem)
    documents["analyze"] = baseline.to_dict()

    infeasible: Any = None
    if allocation is not None:
        documents["allocate"] = allocation.to_dict()
    elif problem.requirements and any(s.is_optimised for s in problem.tolerance_specs):
        from .allocation import allocate

        say("allocating")
        try:
            allocation = allocate(problem, mode=mode)  # type: ignore[arg-type]
            documents["allocate"] = allocation.to_dict()
        except InfeasibleError as error:
            infeasible = error
            documents["allocate"] = {"status": "infeasible", "message": str(error),
                                     "diagnosis": list(getattr(error, "diagnosis", []))}

    if verification is None and allocation is not None:
        from .verify import verify

        say("verifying")
        options: dict[str, Any] = {"seed": seed}
        if samples is not None:
            options["samples"] = samples
        binding = np.array([o.result.at for o in allocation.requirements], dtype=float)
        verification = verify(problem, allocation.tolerances,
                              extra_poses=binding.reshape(len(binding), -1), **options)
    if verification is not None:
        documents["verify"] = verification.to_dict()

    say("mapping")
    pairs = report_map_pairs(problem)
    maps: list[tuple[str, str, ErrorMap]] = []  # (file name, caption, map)
    for (x, y), outputs in pairs["requirements"]:
        sets = [("baseline", None)]
        if allocation is not None:
            sets.append(("allocated", allocation.tolerances))
        for label, tolerances in sets:
            item = error_map(problem, x, y, output=outputs, tolerances=tolerances,
                             resolution=resolution)
            item.tolerance_source = label
            maps.append((f"map_worst_{label}_{x}_{y}.png",
                         f"Worst-case error of {', '.join(outputs)} over ({x}, {y}), "
                         f"{label} tolerances", item))
    twists = [o.name for o in problem.outputs if o.kind == "twist"]
    if pairs["twist"] is not None:
        x, y = pairs["twist"]
        for name in twists:
            item = error_map(problem, x, y, output=name, signed=True, resolution=resolution)
            maps.append((f"map_signed_{name}_{x}_{y}.png",
                         f"Signed error of {name} (every deviation at +tolerance, baseline) "
                         f"over ({x}, {y}): the form of the paper's Fig. 4", item))
    for file_name, _, item in maps:
        data = _png_bytes(map_figure(item))
        figures.append((file_name, data))
        item.png = str(out / file_name) if format == "md" else None
    documents["maps"] = [item.to_dict() for _, _, item in maps]

    contribution_name = "contributions.png"
    if problem.requirements:
        figures.append((contribution_name, _png_bytes(
            contribution_figure(problem, baseline, allocation))))

    # ------------------------------------------------------------------ the document
    sha, sha_of = problem_sha256(problem)
    stamp = datetime.now(UTC).isoformat(timespec="seconds")
    figure_data = dict(figures)
    blocks: list[Block] = [("h", (1, f"Tolerance report: {problem.name}"))]
    if problem.reference:
        blocks.append(("p", f"Reference: {problem.reference}."))
    blocks.append(("p", f"Problem file `{source_text(problem)}`; generated by tolalloc on {stamp}. "
                   f"Every value is in the file's units: lengths in {units.length}, angles in "
                   f"{units.angle}."))
    summary = []
    if problem.requirements:
        violated = ", ".join(
            f"{r.component.label} {num(units.from_internal(r.worst_case, q), 4)} > "
            f"{num(units.from_internal(r.limit, q), 4)} {units.unit(q)}"
            for r in baseline.results if r.ok is False and r.limit is not None
            for q in [r.component.quantity])
        summary.append("The baseline tolerances " + (
            "meet every requirement" if baseline.ok
            else f"do **not** meet every requirement ({violated})") + ".")
    if allocation is not None:
        doc = documents["allocate"]
        line = f"The least-cost allocation costs {num(doc['total_cost'])}"
        if doc["baseline_cost"] is not None:
            line += f" (baseline {num(doc['baseline_cost'])})"
        line += (", proven over the whole workspace." if doc["certified"] else ".")
        summary.append(line)
    elif infeasible is not None:
        summary.append("The requirements **cannot be met**, even with the tightest options.")
    if verification is not None:
        summary.append("The nonlinear Monte Carlo check " + (
            "passes." if documents["verify"]["ok"] else "**fails**."))
    if summary:
        blocks.append(("p", "**Summary.** " + " ".join(summary)))

    # 1. the problem
    blocks.append(("h", (2, "1. The problem")))
    rows = []
    for p in problem.parameters:
        spec = p.tolerance
        unit = _unit_of(problem, p.quantity)
        rng = "-" if p.range is None else (f"[{num(units.from_internal(p.range[0], p.quantity))}, "
                                           f"{num(units.from_internal(p.range[1], p.quantity))}]")
        if spec is None:
            tol, base = "exact", "-"
        else:
            tol = f"{spec.class_name or 'fixed'} ({spec.kind})"
            base = "-" if spec.baseline is None else (
                f"{spec.baseline_choice + ' = ' if spec.baseline_choice else ''}"
                f"{num(units.from_internal(spec.baseline, p.quantity))} {unit}")
        rows.append([p.name, p.quantity, f"{num(units.from_internal(p.value, p.quantity))} {unit}",
                     rng, tol, base])
    blocks.append(("p", "**Parameters.** A parameter with a range is a motion variable; the "
                   "others stay at their value."))
    blocks.append(("table", (["parameter", "kind", "value", "range", "tolerance", "baseline"],
                             rows, {"value", "baseline"})))
    chain_text = problem.data.get("chains", {}) if isinstance(problem.data, dict) else {}
    blocks.append(("p", "**Chains** (elementary transforms, left to right from the base):"))
    blocks.append(("code", "\n".join(
        f"{name} = {chain_text.get(name, ' '.join(t.kind for t in ts)) if isinstance(chain_text.get(name), str) else ' '.join(t.kind for t in ts)}"  # noqa: E501
        for name, ts in problem.chains.items())))
    blocks.append(("p", "**Outputs.**"))
    blocks.append(("table", (["output", "kind", "chains", "components"],
                             [[o.name, o.kind, ", ".join(o.chains), " ".join(o.components)]
                              for o in problem.outputs], set())))
    if problem.requirements:
        blocks.append(("p", "**Requirements.**"))
        blocks.append(("table", (["requirement", "method", "limit"], [
            [f"{r.output}.{r.component}", r.method,
             f"{num(units.from_internal(r.limit, r.quantity))} {_unit_of(problem, r.quantity)}"]
            for r in problem.requirements], {"limit"})))
    motion = problem.motion_parameters
    blocks.append(("p", "**Workspace.** " + (
        "The box of " + ", ".join(
            f"{p.name} in [{num(units.from_internal(p.range[0], p.quantity))}, "
            f"{num(units.from_internal(p.range[1], p.quantity))}] {_unit_of(problem, p.quantity)}"
            for p in motion if p.range is not None)
        + f"; first pass on a grid of {problem.workspace.grid} per variable, then local "
        f"refinement of the {problem.workspace.starts} best poses per component, and a proven "
        "bound over the continuous box." if motion else "No motion variables: one pose.")))

    # 2. baseline analysis
    blocks.append(("h", (2, "2. Baseline analysis")))
    tol_text = ", ".join(f"{n} = {num(v)}" for n, v in documents["analyze"]["tolerances"].items())
    blocks.append(("p", f"Baseline tolerances: {tol_text}. Worst case over the workspace "
                   "(`bound`: proven upper bound over the whole box)."))
    rows = []
    for line in documents["analyze"]["results"]:
        quantity = "length" if line["component"] in ("x", "y", "z", "norm", "d", "dx", "dy",
                                                      "dz") else "angle"
        shares = sorted(line["contributions"].items(), key=lambda kv: -kv[1])[:3]
        ok = line["ok"]
        rows.append([f"{line['output']}.{line['component']}", line["method"],
                     num(line["worst_case"]), num(line["bound"]), num(line["limit"]),
                     _unit_of(problem, quantity),
                     "-" if ok is None else ("yes" if ok else "**NO**"), _pose_text(line["at"]),
                     ", ".join(f"{n} {100 * s:.0f}%" for n, s in shares if s > 0)])
    blocks.append(("table", (["output.component", "method", "worst case", "bound", "limit",
                              "unit", "ok", "at", "largest shares"], rows,
                             {"worst case", "bound", "limit"})))
    verdict = ("meets every requirement" if baseline.ok else "does **not** meet every requirement")
    if problem.requirements:
        blocks.append(("p", f"The baseline {verdict}"
                       + (" (proven over the whole workspace)." if baseline.certified else ".")))

    # 3. allocation
    blocks.append(("h", (2, "3. Allocation")))
    if allocation is not None:
        doc = documents["allocate"]
        saving = None
        if doc["baseline_cost"] is not None:
            saving = doc["baseline_cost"] - doc["total_cost"]
        text = (f"Least-cost tolerances (mode {doc['mode']}, status {doc['status']}): total "
                f"cost **{num(doc['total_cost'])}**")
        if saving is not None:
            percent = 100 * saving / doc["baseline_cost"] if doc["baseline_cost"] else 0.0
            text += (f" against the baseline's {num(doc['baseline_cost'])} (baseline "
                     f"{'feasible' if doc['baseline_feasible'] else 'infeasible'}): a saving of "
                     f"{num(saving)} ({percent:.1f} %)")
        text += ". " + ("Every requirement is proven over the whole workspace (certified)."
                        if doc["certified"] else "Not certified over the whole workspace.")
        blocks.append(("p", text))
        rows = []
        for name in names:
            entry = doc["parameters"][name]
            p = problem.parameter(name)
            unit = _unit_of(problem, p.quantity)
            rows.append([name, entry.get("baseline_choice") or "-",
                         num(entry.get("baseline_tolerance")), num(entry.get("baseline_cost")),
                         entry["choice"] or "-", num(entry["tolerance"]), unit,
                         num(entry["cost"])])
        blocks.append(("table", (["parameter", "baseline choice", "baseline tolerance",
                                  "baseline cost", "choice", "tolerance", "unit", "cost"], rows,
                                 {"baseline tolerance", "baseline cost", "tolerance", "cost"})))
        rows = []
        largest = max([abs(r["marginal_cost"]) for r in doc["requirements"]
                       if r["marginal_cost"] is not None] or [0.0])

        def marginal(value: float | None) -> str:
            # Solver noise (below 1e-6 of the largest marginal cost) reads as zero.
            if value is not None and largest > 0 and abs(value) < 1e-6 * largest:
                return "≈0"
            return num(value)

        for r in doc["requirements"]:
            quantity = next(q.quantity for q in problem.requirements
                            if q.output == r["output"] and q.component == r["component"]
                            and q.method == r["method"])
            unit = _unit_of(problem, quantity)
            rows.append([f"{r['output']}.{r['component']}", r["method"], num(r["limit"]),
                         num(r["worst_case"]), num(r["bound"]), unit,
                         "yes" if r["binding"] else "no", marginal(r["marginal_cost"]),
                         _pose_text(r["at"])])
        blocks.append(("p", "Each requirement at the allocation: its worst case, the pose that "
                       "attains it (the binding pose when the requirement is active) and its "
                       "marginal cost, the cost saved per unit the limit is relaxed "
                       f"({doc.get('marginal_cost_source', 'exact')})."))
        blocks.append(("table", (["requirement", "method", "limit", "worst case", "bound",
                                  "unit", "binding", "marginal cost", "at"], rows,
                                 {"limit", "worst case", "bound", "marginal cost"})))
        for note in doc.get("notes", []):
            blocks.append(("p", f"Note: {note}."))
    elif infeasible is not None:
        blocks.append(("p", f"**Infeasible:** {infeasible}."))
        rows = [[f"{d['output']}.{d['component']}", d["method"], num(d["limit"]),
                 num(d["least_error"]), d.get("unit", ""),
                 ", ".join(f"{n} {100 * s:.0f}%" for n, s in d.get("dominant", []))]
                for d in documents["allocate"]["diagnosis"]]
        blocks.append(("table", (["requirement", "method", "limit", "least error", "unit",
                                  "dominated by"], rows, {"limit", "least error"})))
    else:
        blocks.append(("p", "Nothing to allocate (no requirement, or no tolerance class)."))
    if problem.requirements:
        blocks.append(("figure", (contribution_name,
                                  "Share of each tolerance in each requirement's worst case, "
                                  "at the pose attaining it: baseline and allocated",
                                  figure_data[contribution_name])))

    # 4. maps
    blocks.append(("h", (2, "4. Error maps")))
    if maps:
        fixed_note = ("Each map sweeps two motion variables over their ranges on a "
                      f"{resolution} x {resolution} grid, the other motion variables at their "
                      "values. ▲ marks the largest value, ▼ the smallest; a dashed line is a "
                      "requirement's limit.")
        if pairs["requirements"]:
            used = " and ".join(f"({x}, {y})" for (x, y), _ in pairs["requirements"])
            fixed_note += (f" The worst-case maps of the required outputs use {used}: the "
                           "pairs of motion variables over which they vary most (over the "
                           "other pairs they are constant or nearly so).")
        blocks.append(("p", fixed_note))
        for file_name, caption, item in maps:
            blocks.append(("figure", (file_name, caption, figure_data[file_name])))
            rows = []
            for c in item.components:
                flat = _is_constant(c.values)
                rows.append([c.label, num(c.min),
                             "(constant)" if flat else _pose_text(item.where(c.argmin)),
                             num(c.max),
                             "(constant)" if flat else _pose_text(item.where(c.argmax)),
                             c.unit, num(c.limit)])
            blocks.append(("table", (["component", "min", "at min", "max", "at max", "unit",
                                      "limit"], rows, {"min", "max", "limit"})))
    else:
        blocks.append(("p", "No map: the problem has fewer than two motion variables."))

    # 5. verification
    blocks.append(("h", (2, "5. Verification")))
    if verification is not None:
        doc = documents["verify"]
        focus = doc.get("focus_samples")
        blocks.append(("p", f"Nonlinear Monte Carlo check of the allocation: {doc['samples']} "
                       "poses uniform over the workspace"
                       + (f" and {focus} more at the binding and worst-case poses" if focus
                          else "")
                       + f", seed {doc['seed']}, deviations {doc.get('distribution', 'uniform')} "
                       "inside the tolerances; the exact (nonlinear) error is compared with "
                       "the first-order one. `vertex` is the exact error at the pose and "
                       "deviation vertex of the linear worst case. Result: "
                       f"**{'pass' if doc['ok'] else 'FAIL'}**."))
        rows = []
        for r in doc["requirements"]:
            vertex = r.get("vertex_check") or {}
            rows.append([f"{r['output']}.{r['component']}", num(r["limit"]),
                         num(r["max_nonlinear"]), num(r["max_linear"]),
                         num(vertex.get("nonlinear")), num(vertex.get("linear")),
                         str(r.get("violations", "-")), "yes" if r["ok"] else "**NO**"])
        blocks.append(("table", (["requirement", "limit", "max nonlinear", "max linear",
                                  "vertex nonlinear", "vertex linear", "violations", "ok"],
                                 rows, {"limit", "max nonlinear", "max linear",
                                        "vertex nonlinear", "vertex linear", "violations"})))
    else:
        blocks.append(("p", "No verification (no allocation)."))

    # 6. reproducibility
    blocks.append(("h", (2, "6. Reproducibility")))
    info = versions()
    width = max(len(k) for k in info) + 2
    lines = [f"{k + ':':<{width}}{v}" for k, v in info.items()]
    lines += [f"{'problem:':<{width}}{source_text(problem)}",
              f"{'SHA-256:':<{width}}{sha} (of the {sha_of})",
              f"{'seed:':<{width}}{seed}",
              f"{'samples:':<{width}}{documents.get('verify', {}).get('samples', '-')}",
              f"{'mode:':<{width}}{mode}",
              f"{'date:':<{width}}{stamp}"]
    command = "tolalloc report"
    if problem.source and not problem.source.startswith("<") and \
            not source_text(problem).endswith("(built into tolalloc)"):
        command += f" {source_text(problem)}"
    command += f" --out {out} --format {format} --seed {seed}"
    if samples is not None:
        command += f" --samples {samples}"
    if resolution != 81:
        command += f" --resolution {resolution}"
    lines.append(f"{'command:':<{width}}{command}")
    blocks.append(("code", "\n".join(lines)))
    json_names = [f"{name}.json" for name in ("analyze", "allocate", "verify", "maps")
                  if name in documents]
    blocks.append(("p", "The numbers above come from the JSON documents beside this report: "
                   + ", ".join(f"`{n}`" for n in json_names) + "."))

    # ------------------------------------------------------------------ writing
    for name in json_names:
        files.append(atomic_write(out / name, json.dumps(documents[name.removesuffix(".json")],
                                                         indent=2, allow_nan=False) + "\n"))
    if format == "md":
        for file_name, data in figures:
            files.append(atomic_write(out / file_name, data))
        report_path = atomic_write(out / "report.md", _render_markdown(blocks))
    else:
        report_path = atomic_write(out / "report.html",
                                   _render_html(f"Tolerance report: {problem.name}", blocks))
    files.append(report_path)
    return ReportResult(out=out, report=report_path, files=files, documents=documents,
                        analysis=baseline, allocation=allocation, verification=verification,
                        maps=[item for _, _, item in maps])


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


def study_pareto_png(rows: Sequence[dict[str, Any]], keys: Sequence[str], *,
                     title: str = "") -> bytes:
    return _png_bytes(study_pareto_figure(rows, keys, title=title))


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


def study_heatmap_png(rows: Sequence[dict[str, Any]], keys: Sequence[str], *,
                      title: str = "") -> bytes:
    return _png_bytes(study_heatmap_figure(rows, keys, title=title))
