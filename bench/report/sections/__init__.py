"""The sections of the report, one module each, in the order they appear (``SECTIONS``). A section is a
function of the ``Context`` that returns a ``Section``, or None when the run has no data for it; a new
section is a new module here and one entry in ``SECTIONS``.

A section module may also define ``findings(ctx) -> list[Finding]``: the sentences it adds to the report's
opening "Findings" (each with its number and the anchor of the section that shows it). ``finding_hooks()``
collects them in the order of ``SECTIONS``; they are called after every section has been built, so a hook
can read what its section left in the ``Context`` (``ctx.breakdowns``)."""

from __future__ import annotations

import sys
from typing import Callable

from ldbench.bench.report.document import Finding, Section

from .closed_loop import section_closed_loop
from .commanded import section_commanded
from .contacts import section_contacts
from .context import Context
from .internal_loading import section_internal_loading
from .invariance import section_invariance
from .notes import section_notes
from .performance import section_profiles
from .provenance import section_provenance
from .sharing import section_sharing
from .summary import section_speed, section_summary
from .sweeps import section_sweeps
from .trajectories import section_trajectories
from .validation import section_validation

SECTIONS: list[Callable[[Context], Section | None]] = [
    section_summary, section_speed, section_profiles, section_sweeps, section_trajectories,
    section_contacts, section_sharing, section_commanded, section_internal_loading, section_invariance,
    section_validation, section_closed_loop, section_notes, section_provenance,
]


def finding_hooks() -> list[Callable[[Context], list[Finding]]]:
    """The ``findings`` function of each section module of ``SECTIONS`` that has one, in section order."""
    hooks: list = []
    for make in SECTIONS:
        hook = getattr(sys.modules.get(make.__module__), "findings", None)
        if callable(hook) and hook not in hooks:
            hooks.append(hook)
    return hooks
