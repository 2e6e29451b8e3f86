"""The document model shared by the Markdown and the HTML renderer (paragraphs, bullets, headings,
tables, figures, sections) and the number formats of the report."""

from __future__ import annotations

import math
import re
from dataclasses import dataclass, field

from ldbench.bench.report import figures as figs


@dataclass
class Para:
    text: str  # inline `code` and **bold** are rendered in both formats


@dataclass
class Bullets:
    items: list[str]


@dataclass
class Heading:
    text: str


@dataclass
class Table:
    header: list[str]
    rows: list[list[str]]
    numeric: list[bool] | None = None  # right-align these columns


@dataclass
class Fig:
    saved: figs.SavedFigure
    caption: str


@dataclass
class Finding:
    """One sentence of the report's "Findings": what the run found, with its number, and the anchor of the
    section that shows it (``Section.anchor``; a finding whose section is not in the report is left out)."""

    text: str
    section: str


@dataclass
class Findings:
    items: list[Finding]


@dataclass
class Details:
    """A collapsed block (HTML ``<details>``; in Markdown a link to ``path`` instead): ``table`` under ``summary``."""

    summary: str
    table: "Table"
    path: str = ""  # a file next to the report with the same data (relative to the report)


@dataclass
class Section:
    anchor: str
    title: str
    blocks: list = field(default_factory=list)


def fmt(x, digits: int = 3) -> str:
    """A number for a table: 3 significant digits, plain between 1e-3 and 1e5, else scientific; NaN is '–'."""
    if x is None:
        return "–"
    try:
        v = float(x)
    except (TypeError, ValueError):
        return str(x)
    if math.isnan(v):
        return "–"
    if math.isinf(v):
        return "inf" if v > 0 else "-inf"
    if v == 0:
        return "0"
    a = abs(v)
    if 1e-3 <= a < 1e5:
        decimals = max(0, digits - 1 - int(math.floor(math.log10(a))))
        return f"{v:.{decimals}f}"
    return f"{v:.{digits - 1}e}"


def sweep_value(x) -> str:
    """A sweep value with the digits that tell it from close neighbours (1.000001 is not 1)."""
    return "–" if x is None or math.isnan(float(x)) else f"{float(x):.7g}"


def num(x: float) -> str:
    """A constant for prose: ``1e-6``, ``10``, ``0.5``."""
    text = f"{x:g}"
    return re.sub(r"e([+-])0*(\d)", lambda m: "e" + ("-" if m.group(1) == "-" else "") + m.group(2), text)


def pct(x) -> str:
    return "–" if x is None or (isinstance(x, float) and math.isnan(x)) else f"{100.0 * float(x):.1f}"


def code(s: str) -> str:
    return f"`{s}`"
