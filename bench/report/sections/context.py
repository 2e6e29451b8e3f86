"""What every section reads: the run, the palette, the figure directory and cached per-set summaries."""

from __future__ import annotations

import re
from dataclasses import dataclass, field
from pathlib import Path

import pandas as pd

from ldbench.bench.report import figures as figs
from ldbench.bench.report.data import RunData
from ldbench.bench.report.document import Fig
from ldbench.bench.report.stats import Breakdown, set_summary


@dataclass
class Context:
    run: RunData
    palette: figs.Palette
    figure_dir: Path
    out_dir: Path | None = None  # the report's directory (tables/ goes there)
    summaries: dict[str, pd.DataFrame] = field(default_factory=dict)
    breakdowns: dict[str, dict[str, Breakdown]] = field(default_factory=dict)
    rates: dict[str, pd.DataFrame] = field(default_factory=dict)

    def rows(self, set_name: str) -> pd.DataFrame:
        s = self.run.solutions
        return s[s["set"] == set_name]

    def timings(self, set_name: str) -> pd.DataFrame | None:
        t = self.run.timings
        if t is None or "set" not in t:
            return None
        return t[t["set"] == set_name]

    def figure(self, fig, name: str, caption: str) -> Fig:
        return Fig(figs.save(fig, self.figure_dir, _slug(name)), caption)

    def summary(self, set_name: str) -> pd.DataFrame:
        if set_name not in self.summaries:
            self.summaries[set_name] = set_summary(self.rows(set_name), self.timings(set_name), self.run.timing_samples)
        return self.summaries[set_name]


def _slug(text: str) -> str:
    return re.sub(r"[^a-z0-9]+", "-", text.lower()).strip("-")
