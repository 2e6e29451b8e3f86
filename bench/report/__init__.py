"""The comparison report of one run (DESIGN section 8): ``report.md``, ``report.html`` and ``figures/``.

``write_report(run_dir, out_dir=None)`` reads a results directory and writes the report into ``out_dir``
(default: the results directory). Every section fills itself from whatever the run contains and is left
out when the run has no data for it. The Markdown file links the figures (SVG, plus PNG for quick
viewing); the HTML file is one self-contained page with the SVG inlined (no network, readable offline).
Tables keep one row per method configuration, sorted by method key, so that two reports diff line by line.

Where things live: ``data`` (loading a run), ``stats`` (the numbers), ``sections/`` (one module per
section), ``document`` and ``render`` (the document model and its Markdown and HTML renderers),
``figures`` and ``profiles`` (plots), ``compare`` (two runs side by side).
"""

from __future__ import annotations

from pathlib import Path

from ldbench.bench import ResultsError, __version__
from ldbench.bench.report import figures as figs
from ldbench.bench.report.data import RunData, load_run
from ldbench.bench.report.document import Fig, Para, Section
from ldbench.bench.report.render import render_html, render_markdown
from ldbench.bench.report.sections import SECTIONS, Context

__all__ = ["RunData", "build", "load_run", "write_report"]


FIGURE_MANIFEST = ".ldbench-figures"  # in figures/: the files the last report written there made


def build(run: RunData, out_dir: Path) -> tuple[str, list, list[Section]]:
    """The title, introduction and sections of the report of ``run`` (figures written under ``out_dir``).

    The figures of an earlier report into the same directory are removed first (they would otherwise
    linger unlinked), and only those: ``figures/.ldbench-figures`` lists what each report wrote, so files
    of the user's own in that folder are never touched."""
    figure_dir = out_dir / "figures"
    manifest = figure_dir / FIGURE_MANIFEST
    if manifest.is_file():
        for name in manifest.read_text(encoding="utf-8").splitlines():
            if name and name == Path(name).name and name != FIGURE_MANIFEST:
                (figure_dir / name).unlink(missing_ok=True)
    ctx = Context(run, figs.Palette(run.method_keys + run.simulation_method_keys), figure_dir)
    sections = [s for s in (make(ctx) for make in SECTIONS) if s is not None and s.blocks]
    written = sorted({p.name for s in sections for b in s.blocks if isinstance(b, Fig)
                      for p in (b.saved.svg_path, b.saved.png_path)})
    if written:
        manifest.write_text("".join(f"{name}\n" for name in written), encoding="utf-8")
    else:
        manifest.unlink(missing_ok=True)
    n_sets = len(run.sets)
    title = f"ldbench report: run {run.run_id}"
    parts = []
    if n_sets:
        parts.append(f"compares {len(run.method_keys)} method configurations on {n_sets} problem "
                     f"set{'s' if n_sets != 1 else ''} ({', '.join(f'`{s}`' for s in run.sets)})")
    if run.simulation is not None:
        scenarios = list(dict.fromkeys(run.simulation["scenario"]))
        parts.append(f"{'and shows' if n_sets else 'shows'} {len(run.simulation_method_keys)} method configurations "
                     f"inside a cooperative controller on simulated arms in {len(scenarios)} closed-loop "
                     f"scenario{'s' if len(scenarios) != 1 else ''}")
    intro = [Para(
        f"This report {' '.join(parts)}. Each section appears only "
        f"when the run has data for it; every number comes from the results directory `{run.run_id}` and every "
        f"time was measured on the machine named under Provenance, so compare times only within this report. "
        f"Written by `ldbench report` (ldbench {__version__}).")]
    return title, intro, sections


def write_report(run_dir, out_dir=None, *, note=None) -> Path:
    """Write ``report.md``, ``report.html`` and ``figures/`` for the results in ``run_dir`` into ``out_dir``
    (default: ``run_dir``); returns the path of ``report.html``. ``note(line)`` hears of every damaged chunk
    of an interrupted run that was skipped."""
    run = load_run(run_dir)
    for line in run.damaged:
        if note is not None:
            note(line)
    out = Path(out_dir) if out_dir is not None else run.directory
    try:
        out.mkdir(parents=True, exist_ok=True)
        title, intro, sections = build(run, out)
        (out / "report.md").write_text(render_markdown(title, intro, sections, out), encoding="utf-8")
        page = out / "report.html"
        page.write_text(render_html(title, intro, sections), encoding="utf-8")
    except OSError as exc:
        where = getattr(exc, "filename", None) or out
        raise ResultsError(f"report: {str(where)!r} cannot be written ({exc.strerror or exc})") from None
    return page
