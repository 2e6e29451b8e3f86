"""Figures of the report: matplotlib (Agg) line panels saved as SVG (inlined in the HTML page) and PNG.

Every figure of one report draws a method configuration with the same colour, line style and marker
(``Palette``, keyed by the sorted list of the run's method keys), names it in a legend below the panels,
labels each axis with its unit and switches an axis to a log scale when its values span decades.
"""

from __future__ import annotations

import io
import re
from dataclasses import dataclass, field
from pathlib import Path
from typing import Sequence

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402
from matplotlib import ticker  # noqa: E402

# Twenty-four colours that stay apart from each other on white (tab10 followed by darker or shifted hues).
_COLOURS = (
    "#1f77b4", "#ff7f0e", "#2ca02c", "#d62728", "#9467bd", "#8c564b", "#e377c2", "#7f7f7f", "#bcbd22", "#17becf",
    "#393b79", "#e6550d", "#637939", "#843c39", "#7b4173", "#3182bd", "#31a354", "#756bb1", "#636363", "#b5a000",
    "#a55194", "#00a087", "#f0027f", "#6b4c00",
)
_LINESTYLES = ("-", "--", "-.", ":")
_MARKERS = ("o", "s", "^", "D", "v", "P", "X", "<", ">", "*")

# Values span "decades" (and get a log axis) when max / min of the positive values reaches this.
DECADES_RATIO = 100.0

_RC = {
    "font.size": 9,
    "axes.titlesize": 10,
    "axes.labelsize": 9,
    "legend.fontsize": 8,
    "xtick.labelsize": 8,
    "ytick.labelsize": 8,
    "axes.grid": True,
    "grid.alpha": 0.3,
    "svg.hashsalt": "ldbench",  # deterministic SVG ids: a regenerated report diffs only where data changed
    "svg.fonttype": "path",     # text as paths: renders the same without the fonts installed
}


@dataclass(frozen=True)
class Style:
    color: str
    linestyle: str
    marker: str


# The built-in method families, each with its own colour in every figure of every report; a family of a
# plugin gets one of the colours after these (in the sorted order of the run's other families).
FAMILY_ORDER = ("s-inverse", "s-inverse-qp", "pinv", "pinv-weighted", "nonsqueezing", "gradient-projection",
                "qp-cvxpy", "qp-osqp", "qp-qpsolvers", "min-torque", "min-max", "virtual-linkage")


def family_of(key: str) -> str:
    """The method family of a configuration key: its name without the parameters."""
    return key.split("[", 1)[0]


class Palette:
    """A fixed style per method key: one colour per method family (the built-in families always the same,
    ``FAMILY_ORDER``), and within a family a line style and marker per configuration (sorted keys), so a
    method looks the same in every figure of a report and a family the same across reports."""

    def __init__(self, keys: Sequence[str]) -> None:
        self.keys = sorted(set(keys))
        families = sorted({family_of(k) for k in self.keys} - set(FAMILY_ORDER))
        self._family = {f: i for i, f in enumerate((*FAMILY_ORDER, *families))}
        members: dict[str, list[str]] = {}
        for k in self.keys:
            members.setdefault(family_of(k), []).append(k)
        self._member = {k: j for ks in members.values() for j, k in enumerate(ks)}

    def style(self, key: str) -> Style:
        if key not in self._member:
            raise KeyError(f"method key {key!r} is not in the palette")
        i, j = self._family[family_of(key)], self._member[key]
        n = len(_COLOURS)
        # Once the colours are used up, the line style and marker shift, so that no two keys look the same.
        shift = i // n
        return Style(_COLOURS[i % n], _LINESTYLES[(j + shift) % len(_LINESTYLES)],
                     _MARKERS[(j + 3 * shift) % len(_MARKERS)])

    def color(self, key: str) -> str:
        return self.style(key).color


def spans_decades(values) -> bool:
    """True when the positive finite values reach a max/min ratio of ``DECADES_RATIO`` and none is <= 0."""
    v = np.asarray(values, dtype=float).ravel()
    v = v[np.isfinite(v)]
    if v.size < 2 or (v <= 0).any():
        return False
    return bool(v.max() / v.min() >= DECADES_RATIO)


@dataclass
class Series:
    """One line of a panel: a method key (or a reference line with ``label`` and no key) and its points."""

    x: np.ndarray
    y: np.ndarray
    key: str | None = None
    label: str | None = None
    step: bool = False
    reference: bool = False  # a guide line (identity, threshold): black, dashed, drawn under the data
    points: bool = False     # markers only, no line (one point per method in a scatter panel)


@dataclass
class Panel:
    title: str
    xlabel: str
    ylabel: str
    series: list[Series] = field(default_factory=list)
    xlog: bool | None = None  # None: decide from the data
    ylog: bool | None = None
    ylim: tuple[float, float] | None = None
    hline: tuple[float, str] | None = None  # (y, label) of a threshold drawn across the panel
    xinvert: bool = False  # draw the x axis from high to low values
    symlog: float | None = None  # both axes symmetric-log, linear below this value (zeros stay on the axes)
    xsymlog: float | None = None  # the x axis alone symmetric-log, linear below this value


def _positive_range(arrays: list[np.ndarray]) -> tuple[float, float]:
    v = np.concatenate([np.asarray(a, dtype=float).ravel() for a in arrays]) if arrays else np.zeros(0)
    v = v[np.isfinite(v) & (v > 0)]
    return (float(v.min()), float(v.max())) if v.size else (1.0, 10.0)


def _decide_log(flag: bool | None, arrays: list[np.ndarray]) -> bool:
    if flag is not None:
        return flag
    if not arrays:
        return False
    return spans_decades(np.concatenate([np.asarray(a, dtype=float).ravel() for a in arrays]))


# Figure layout in inches: fixed margins instead of a layout engine (one draw per saved file, and the same
# geometry for every figure of a report).
_LEFT, _RIGHT, _TOP = 0.8, 0.2, 0.35      # y tick labels and label / right edge / panel title
_HGAP, _WGAP = 0.85, 0.95                  # between panel rows (x label + next title) / columns (y label)
_XLABEL = 0.55                             # below the last row of panels, before the legend
_LEGEND_ROW = 0.19                         # one row of legend entries


def line_panels(panels: Sequence[Panel], palette: Palette, *, ncols: int = 2, panel_size=(3.1, 2.1),
                markers: bool = False) -> plt.Figure:
    """A figure of line panels with one shared legend below them, naming each method configuration.

    ``panel_size`` is the size of each plotting area in inches (without tick labels and titles).
    """
    n = len(panels)
    ncols = max(1, min(ncols, n))
    nrows = int(np.ceil(n / ncols))
    pw, ph = panel_size
    with plt.rc_context(_RC):
        fig, axes = plt.subplots(nrows, ncols, squeeze=False)
        legend: dict[str, object] = {}
        for ax, panel in zip(axes.flat, panels):
            _draw_panel(ax, panel, palette, markers, legend)
        for ax in list(axes.flat)[n:]:
            ax.set_visible(False)
        width = _LEFT + ncols * pw + (ncols - 1) * _WGAP + _RIGHT
        longest = max((len(label) for label in legend), default=1)
        per_row = max(1, min(len(legend), 4, int((width - 0.4) * 72 / (5.0 * longest + 36)))) if legend else 1
        legend_rows = int(np.ceil(len(legend) / per_row)) if legend else 0
        bottom = _XLABEL + legend_rows * _LEGEND_ROW + (0.1 if legend else 0.0)
        height = _TOP + nrows * ph + (nrows - 1) * _HGAP + bottom
        fig.set_size_inches(width, height)
        fig.subplots_adjust(left=_LEFT / width, right=1 - _RIGHT / width, top=1 - _TOP / height,
                            bottom=bottom / height, wspace=_WGAP / pw, hspace=_HGAP / ph)
        if legend:
            fig.legend(list(legend.values()), list(legend.keys()), loc="lower center", ncols=per_row,
                       frameon=False, bbox_to_anchor=(0.5, 0.02 / height), borderaxespad=0.0,
                       handlelength=2.8, columnspacing=1.6)
    return fig


def _draw_panel(ax, panel: Panel, palette: Palette, markers: bool, legend: dict) -> None:
    xs = [s.x for s in panel.series if not s.reference]
    ys = [s.y for s in panel.series if not s.reference]
    xlog = _decide_log(panel.xlog, xs)
    ylog = _decide_log(panel.ylog, ys)
    drawn = 0
    for s in panel.series:
        x = np.asarray(s.x, dtype=float)
        y = np.asarray(s.y, dtype=float)
        if s.reference:
            (line,) = ax.plot(x, y, color="black", linestyle=(0, (4, 3)), linewidth=1.0, zorder=1)
            legend.setdefault(s.label or "reference", line)
            continue
        st = palette.style(s.key)
        if s.points:
            # Markers drawn first are larger and hollow, so that coinciding points of several methods stay visible.
            size = max(4.0, 11.0 - 0.35 * drawn)
            drawn += 1
            (line,) = ax.plot(x, y, linestyle="none", marker=st.marker, markersize=size, markerfacecolor="none",
                              markeredgecolor=st.color, markeredgewidth=1.3, zorder=3)
            legend.setdefault(s.label or s.key, line)
            continue
        # Lines drawn first are wider, so that a line hidden under later ones still shows at its edges.
        width = max(1.0, 2.2 - 0.15 * drawn)
        drawn += 1
        kw = dict(color=st.color, linestyle=st.linestyle, linewidth=width, zorder=2)
        if markers and x.size <= 40:
            kw.update(marker=st.marker, markersize=3.5)
        if s.step:
            kw["drawstyle"] = "steps-post"
        (line,) = ax.plot(x, y, **kw)
        legend.setdefault(s.label or s.key, line)
    if panel.hline is not None:
        value, label = panel.hline
        # thin, black and solid: no method line looks like it (the palette's grey is dotted and wider)
        line = ax.axhline(value, color="black", linestyle="-", linewidth=0.8, zorder=1)
        legend.setdefault(label, line)
    if panel.symlog is not None:
        ax.set_xscale("symlog", linthresh=panel.symlog)
        ax.set_yscale("symlog", linthresh=panel.symlog)
        xlog = ylog = False
    if panel.xsymlog is not None:
        ax.set_xscale("symlog", linthresh=panel.xsymlog)
        ax.set_xticks(_symlog_ticks(xs, panel.xsymlog))
        ax.xaxis.set_major_formatter(ticker.FuncFormatter(lambda v, _: "0" if v == 0 else f"{v:.0e}".replace("e-0", "e-").replace("e+00", "")))
        ax.xaxis.set_minor_locator(ticker.NullLocator())
        xlog = False
    if xlog:
        ax.set_xscale("log")
        lo, hi = _positive_range(xs)
        if hi / lo < 1e3:  # a short log axis: label 1, 2, 5, 10, ... instead of the decades alone
            ax.xaxis.set_major_locator(ticker.LogLocator(base=10, subs=(1.0, 2.0, 5.0)))
            ax.xaxis.set_major_formatter(ticker.FuncFormatter(lambda v, _: f"{v:g}"))
            ax.xaxis.set_minor_formatter(ticker.NullFormatter())
    if ylog:
        ax.set_yscale("log")
    if panel.ylim is not None:
        ax.set_ylim(*panel.ylim)
    if panel.xinvert:
        ax.invert_xaxis()
    ax.set_title(panel.title)
    ax.set_xlabel(panel.xlabel)
    ax.set_ylabel(panel.ylabel)


def _symlog_ticks(arrays: list[np.ndarray], linthresh: float) -> list[float]:
    """Ticks of a symmetric-log axis: 0 and every second decade on each side that the data reach."""
    v = np.concatenate([np.asarray(a, dtype=float).ravel() for a in arrays]) if arrays else np.zeros(0)
    v = v[np.isfinite(v)]
    ticks = [0.0]
    for sign in (1.0, -1.0):
        side = np.abs(v[sign * v > linthresh])
        if side.size:
            hi, lo = int(np.ceil(np.log10(side.max()))), int(np.floor(np.log10(side.min())))
            step = 2 if hi - lo > 4 else max(1, hi - lo)
            ticks += [sign * 10.0 ** k for k in range(hi, lo - 1, -step)]
    return sorted(ticks)


_ID = re.compile(r'\bid="([^"]+)"')


def inline_svg(svg: str, prefix: str) -> str:
    """The SVG markup without its XML prolog, every id prefixed so that many figures share one page."""
    start = svg.find("<svg")
    svg = svg[start:] if start >= 0 else svg
    ids = set(_ID.findall(svg))
    if not ids:
        return svg

    def rename(match: re.Match) -> str:
        name = match.group(2)
        return f"{match.group(1)}{prefix}-{name}" if name in ids else match.group(0)

    svg = re.sub(r'(\bid=")([^"]+)', rename, svg)
    svg = re.sub(r'(url\(#)([^)]+)', rename, svg)
    svg = re.sub(r'(href="#)([^"]+)', rename, svg)
    return svg


@dataclass
class SavedFigure:
    name: str
    svg_path: Path
    png_path: Path
    svg: str  # the markup, ready to inline


def save(fig: plt.Figure, directory: Path, name: str, dpi: int = 110) -> SavedFigure:
    """Write ``name.svg`` and ``name.png`` into ``directory`` and close the figure."""
    directory.mkdir(parents=True, exist_ok=True)
    buf = io.StringIO()
    with plt.rc_context(_RC):
        fig.savefig(buf, format="svg", metadata={"Date": None})
        svg = buf.getvalue()
        svg_path = directory / f"{name}.svg"
        svg_path.write_text(svg, encoding="utf-8")
        png_path = directory / f"{name}.png"
        fig.savefig(png_path, format="png", dpi=dpi, metadata={"Software": None})
    plt.close(fig)
    return SavedFigure(name, svg_path, png_path, svg)


def decimate(x, y, max_points: int = 600) -> tuple[np.ndarray, np.ndarray]:
    """At most about ``max_points`` points of a long line, keeping each bucket's minimum and maximum so that
    spikes survive (for drawing only; statistics use the full data)."""
    x = np.asarray(x, dtype=float)
    y = np.asarray(y, dtype=float)
    if x.size <= max_points:
        return x, y
    buckets = np.array_split(np.arange(x.size), max_points // 2)
    keep: list[int] = []
    for b in buckets:
        yb = y[b]
        if np.isfinite(yb).any():
            lo, hi = int(b[np.nanargmin(yb)]), int(b[np.nanargmax(yb)])
            keep.extend(sorted({lo, hi}))
        else:
            keep.append(int(b[0]))
    idx = np.asarray(keep)
    return x[idx], y[idx]
