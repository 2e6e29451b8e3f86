"""Section "Provenance": commit, machine, library versions, method settings and the sets' options."""

from __future__ import annotations

from typing import Any

from ldbench.bench.report.document import Bullets, Heading, Section, Table, code, fmt
from ldbench.bench.report.sections.context import Context
from ldbench.bench.report.sections.summary import _set_description
from ldbench.bench.report.stats import _median


def _flatten(d: Any, prefix: str = "") -> list[tuple[str, str]]:
    """Nested dicts as (dotted key, text) pairs."""
    if isinstance(d, dict):
        out: list[tuple[str, str]] = []
        for k, v in d.items():
            out.extend(_flatten(v, f"{prefix}{k}."))
        return out
    label = prefix[:-1] if prefix.endswith(".") else prefix
    if isinstance(d, (list, tuple)):
        return [(label, ", ".join(str(x) for x in d))]
    return [(label, str(d))]


def _blas_text(blas: Any) -> str:
    try:
        info = blas["numpy"]["blas"]
        text = f"{info.get('name', '?')} {info.get('version', '')}".strip()
        config = info.get("openblas configuration")
        return f"{text} ({config})" if config else text
    except (KeyError, TypeError):
        return "–"


def section_provenance(ctx: Context) -> Section | None:
    run = ctx.run
    meta = run.meta
    prov = meta.get("provenance", {}) if isinstance(meta.get("provenance"), dict) else {}
    config = meta.get("config", {}) if isinstance(meta.get("config"), dict) else {}
    git = prov.get("git", {}) if isinstance(prov.get("git"), dict) else {}
    rows: list[list[str]] = []
    add = lambda item, value: rows.append([item, str(value)]) if value not in (None, "", {}) else None
    commit = git.get("commit")
    if commit:
        add("commit", f"{commit}" + (" (with uncommitted changes)" if git.get("dirty") else ""))
    add("configuration", f"{config.get('source', '')}: {config.get('description', '')}".strip(": "))
    add("state", meta.get("state"))
    add("started", meta.get("created"))
    add("finished", meta.get("finished"))
    if prov.get("cpu"):
        add("machine", f"{prov['cpu']}, {prov.get('cpu_count', '?')} logical CPUs; {prov.get('platform', '')}")
    add("Python", f"{prov.get('python', '')} ({prov.get('implementation', '')})" if prov.get("python") else None)
    add("ldbench", prov.get("ldbench"))
    if prov.get("blas"):
        add("BLAS", _blas_text(prov["blas"]))
    timing = config.get("timing", {})
    if isinstance(timing, dict) and timing:
        text = f"sample {timing.get('sample')} instances per set, {timing.get('rounds')} rounds" if timing.get("enabled", True) else "off"
        if run.timings is not None and "timer_ns" in run.timings and run.timings["timer_ns"].notna().any():
            text += f"; clock overhead {fmt(_median(run.timings['timer_ns']))} ns (not subtracted)"
        add("timing", text)
    durations = meta.get("durations")
    if isinstance(durations, dict) and durations:
        add("durations (s)", ", ".join(f"{k.removesuffix('_s')} {fmt(v)}" for k, v in durations.items()))
    blocks: list = []
    if rows:
        blocks.append(Table(["item", "value"], rows))
    packages = prov.get("packages")
    if isinstance(packages, dict) and packages:
        blocks.append(Heading("Library versions"))
        blocks.append(Table(["package", "version"], [[code(k), str(v)] for k, v in packages.items()]))
    table = []
    for key in run.method_keys:
        info = run.method_info(key)
        settings = info.get("settings", {})
        versions = info.get("solver_versions", {})
        set_text = "; ".join(f"{k}={v}" for k, v in _flatten(settings)) if isinstance(settings, dict) and settings else (str(settings) if settings else "–")
        ver_text = ", ".join(f"{k} {v}" for k, v in versions.items()) if isinstance(versions, dict) and versions else "–"
        caps = ", ".join(info.get("capabilities", [])) or "–"
        table.append([code(key), caps, ver_text, set_text])
    if table:
        blocks.append(Heading("Method configurations and the settings they ran with"))
        blocks.append(Table(["method", "capabilities", "solver versions", "settings"], table))
    set_rows = []
    for name in run.sets:
        options = run.set_options(name)
        opts = ", ".join(f"{k}={v}" for k, v in options.items()) if options else "–"
        set_rows.append([code(name), str(ctx.rows(name)["instance"].nunique()), opts, _set_description(name)])
    if set_rows:
        blocks.append(Heading("Problem sets"))
        blocks.append(Table(["set", "instances", "options", "description"], set_rows, [False, True, False, False]))
    notes = meta.get("notes")
    if isinstance(notes, list) and notes:
        blocks.append(Heading("Notes of the run"))
        blocks.append(Bullets([str(n) for n in notes]))
    return Section("provenance", "Appendix: provenance", blocks)
