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

from dataclasses import dataclass, field
from pathlib import Path

from ldbench.bench import ResultsError, __version__
from ldbench.bench.report import figures as figs
from ldbench.bench.report.data import RunData, load_run
from ldbench.bench.report.document import Fig, Findings, Para, Section
from ldbench.bench.report.render import render_html, render_markdown
from ldbench.bench.report.sections import SECTIONS, Context, finding_hooks

__all__ = ["RunData", "Written", "build", "load_run", "write", "write_report"]


FIGURE_MANIFEST = ".ldbench-figures"  # in figures/: the files the last report written there made


def build(run: RunData, out_dir: Path, progress=None) -> tuple[str, list, list[Section]]:
    """The title, introduction and sections of the report of ``run`` (figures written under ``out_dir``),
    the "Findings" first. ``progress(done, total, name)`` hears of each section as it is built.

    The figures of an earlier report into the same directory are removed first (they would otherwise
    linger unlinked), and only those: ``figures/.ldbench-figures`` lists what each report wrote, so files
    of the user's own in that folder are never touched."""
    figure_dir = out_dir / "figures"
    manifest = figure_dir / FIGURE_MANIFEST
    if manifest.is_file():
        for name in manifest.read_text(encoding="utf-8").splitlines():
            if name and name == Path(name).name and name != FIGURE_MANIFEST:
                (figure_dir / name).unlink(missing_ok=True)
    ctx = Context(run, figs.Palette(run.method_keys + run.simulation_method_keys), figure_dir, out_dir=out_dir)
    sections = []
    for i, make in enumerate(SECTIONS):
        if progress is not None:
            progress(i, len(SECTIONS) + 1, make.__name__.removeprefix("section_").replace("_", " "))
        s = make(ctx)
        if s is not None and s.blocks:
            sections.append(s)
    if progress is not None:
        progress(len(SECTIONS), len(SECTIONS) + 1, "findings")
    found = findings_section(ctx, sections)
    if found is not None:
        sections.insert(0, found)
    if progress is not None:
        progress(len(SECTIONS) + 1, len(SECTIONS) + 1, "done")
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
        parts.append(f"{len(run.method_keys)} method configurations on {n_sets} problem set{'s' if n_sets != 1 else ''}")
    if run.simulation is not None:
        scenarios = list(dict.fromkeys(run.simulation["scenario"]))
        parts.append(f"{len(run.simulation_method_keys)} in closed loop on {len(scenarios)} "
                     f"scenario{'s' if len(scenarios) != 1 else ''}")
    intro = [Para(
        f"{' and '.join(parts).capitalize()}; every number comes from the results directory `{run.run_id}`, every "
        f"time from one machine (compare times only within this report); provenance in the appendix; written by "
        f"ldbench {__version__}.")]
    return title, intro, sections


def findings(ctx: Context, sections: list[Section]) -> list:
    """What the hooks of the sections found (``Finding`` list), those whose section is in the report."""
    present = {s.anchor for s in sections}
    out = []
    for hook in finding_hooks():
        out.extend(f for f in hook(ctx) if f.section in present)
    return out


def findings_section(ctx: Context, sections: list[Section]) -> Section | None:
    found = findings(ctx, sections)
    return Section("findings", "Findings", [Findings(found)]) if found else None


@dataclass
class Written:
    """What ``write`` wrote: the two report files, and the findings it opens with."""

    markdown: Path
    html: Path
    findings: list = field(default_factory=list)


def write_report(run_dir, out_dir=None, *, note=None, progress=None) -> Path:
    """Write ``report.md``, ``report.html``, ``figures/`` and ``tables/`` (one CSV of every summary column
    per set) for the results in ``run_dir`` into ``out_dir`` (default: ``run_dir``); returns the path of
    ``report.html``. ``note(line)`` hears of every damaged chunk of an interrupted run that was skipped;
    ``progress(done, total, name)`` of each section as it is built."""
    return write(run_dir, out_dir, note=note, progress=progress).html


def write(run_dir, out_dir=None, *, note=None, progress=None) -> Written:
    """``write_report``, returning both paths and the findings."""
    run = load_run(run_dir)
    for line in run.damaged:
        if note is not None:
            note(line)
    out = Path(out_dir) if out_dir is not None else run.directory
    try:
        out.mkdir(parents=True, exist_ok=True)
        title, intro, sections = build(run, out, progress)
        markdown = out / "report.md"
        markdown.write_text(render_markdown(title, intro, sections, out), encoding="utf-8")
        page = out / "report.html"
        page.write_text(render_html(title, intro, sections), encoding="utf-8")
    except OSError as exc:
        where = getattr(exc, "filename", None) or out
        raise ResultsError(f"report: {str(where)!r} cannot be written ({exc.strerror or exc})") from None
    found = sections[0].blocks[0].items if sections and sections[0].anchor == "findings" else []
    return Written(markdown, page, list(found))
