"""``ldbench export``: a problem set as ``.npz`` instances or as the QP matrices of every instance."""

from __future__ import annotations

import argparse
from pathlib import Path

import numpy as np

from ldbench import problems
from ldbench.bench import ConfigError

QP_FORMAT = "ldbench-qp-1"
QP_DOC = ("minimise 1/2 x^T P x + q^T x  s.t.  A x = b,  lb <= x <= ub,  G x <= h; per instance k: P[k] (12,12), "
          "q[k] (12,), A[k] (6,12), b[k] (6,), lb[k], ub[k] (12,) (+-inf: no bound), G[k] (m,12), h[k] (m,) "
          "(the joint-torque rows -tau_max <= bias + J^T f <= tau_max as [C; -C] x <= [tau_max - bias; "
          "tau_max + bias], m = 0 without arms; inf: no limit); x = f = [F1; n1; F2; n2] in SI units. "
          "Contact grasps: the rows of C go on with the contact rows of the inscribed 8-sided friction pyramid "
          "(the QP of qp-osqp); friction[k] (m,) marks its facet rows, and the exact model is the QP without "
          "them plus the second-order cones |cones[k, c, 1:] x| <= cones[k, c, 0] x, c = 0, 1 (NaN without "
          "contacts); rows of zeros with h = inf pad instances with fewer rows")


def qp_arrays(pset: problems.ProblemSet) -> dict[str, np.ndarray]:
    """The QP of every instance (``QP_DOC``), with the instance's own weights."""
    from ldbench.methods import contacts, qp_common

    forms = [qp_common.formulate(p) for p in pset]
    shapes = {f.n_joint for f in forms}
    if len(shapes) > 1:
        raise ConfigError(f"export {pset.name!r}: instances have different numbers of joints ({sorted(shapes)}); "
                          f"the qp format needs one shape per set")
    m = max(f.C.shape[0] for f in forms)
    n = len(pset)
    G, h = np.zeros((n, 2 * m, 12)), np.full((n, 2 * m), np.inf)
    friction = np.zeros((n, 2 * m), dtype=bool)
    cones = np.full((n, 2, 3, 12), np.nan)
    for k, (p, f) in enumerate(zip(pset, forms)):
        rows = f.C.shape[0]
        G[k, :rows], G[k, m:m + rows] = f.C, -f.C
        h[k, :rows], h[k, m:m + rows] = f.c_upper, -f.c_lower
        if p.contacts is not None:
            facet = np.zeros(rows, dtype=bool)
            facet[f.n_joint:] = contacts.contact_constraints(p).kind == "friction"
            friction[k, :rows] = friction[k, m:m + rows] = facet
            cones[k] = contacts.contact_constraints(p, "soc").cones
    out = {
        "format": np.array(QP_FORMAT), "doc": np.array(QP_DOC), "set_name": np.array(pset.name),
        "names": pset.names, "P": np.stack([np.diag(f.w) for f in forms]), "q": np.zeros((n, 12)),
        "A": np.stack([f.L for f in forms]), "b": np.stack([f.Y for f in forms]),
        "lb": np.stack([f.lower for f in forms]), "ub": np.stack([f.upper for f in forms]), "G": G, "h": h,
    }
    if pset.has_contacts:
        out.update(friction=friction, cones=cones)
    return out


def cmd_export(args: argparse.Namespace) -> int:
    from ldbench.bench.run.config import parse_set_spec

    spec = parse_set_spec(args.set, "export")
    pset = problems.get_set(spec.name, **spec.options)
    out = Path(args.out or f"{spec.name}{'' if args.format == 'npz' else '-qp'}.npz")
    if out.suffix != ".npz":
        raise ConfigError(f"--out {str(out)!r}: the rule is a file name ending in .npz")
    if args.format == "npz":
        pset.save(out)
    else:
        with open(out, "wb") as fh:
            np.savez(fh, **qp_arrays(pset))
    print(f"{out}: {len(pset)} instances of {pset.name!r} ({args.format})")
    return 0


def add_cli(sub) -> None:
    p = sub.add_parser("export", help="write a problem set as .npz (instances) or as QP matrices",
                       description="npz: ProblemSet.save (bit-identical on load). qp: " + QP_DOC)
    p.add_argument("set", metavar="SET", help="set name, or name[k=v,...] with build options")
    p.add_argument("--format", choices=["npz", "qp"], default="npz", help="what to write (default: npz)")
    p.add_argument("--out", metavar="F", help="output file (.npz; default: SET.npz or SET-qp.npz)")
    p.set_defaults(handler=cmd_export)
