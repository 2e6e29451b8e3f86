"""The method contract suite (DESIGN section 4), shared by ``ldbench check-method`` and pytest.

``run_contract(method)`` runs every check of ``CHECKS`` against a ``Method`` subclass (with its defaults or
the given parameters), a configured instance or a method string, on a small sample built for the purpose
(``contract_sample()``): the ``beam`` cases, a few ``random`` boxes and a short ``lift`` trajectory, all
with hand-built 7-joint arms whose joints are unlimited; instances whose force or joint-torque limits are
feasible by construction; one instance that is infeasible by hand; and three contact grasps built by hand
(a 2 kg box pressed between two palms, mu = 0.5, as point contacts and as patches, each hand must squeeze
with at least 9.81 / 0.5 = 19.62 N; and with mu = 0.3 and a 30 N bound on F_x, which no squeeze can hold). Each check passes, fails or is
skipped (with the reason). A method that raises fails the check with the exception and the instance, and
the suite goes on. ``assert_contract(method)`` raises ``AssertionError`` listing the failures (for a
plugin's own tests).
"""
from __future__ import annotations

import functools
import inspect
import traceback
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Callable, Mapping

import numpy as np

from ldbench import problems
from ldbench.methods import BatchSolution, Method, MethodError, Solution, registry
from ldbench.methods.base import STATUSES
from ldbench.methods.s_inverse import proposed_closed_form

SAME_TOL = 1e-12        # "equal": |a - b|_inf <= SAME_TOL * max(1, |a|_inf)
RESIDUAL_TOL = 1e-6     # a solved answer satisfies L f = Y to this relative residual (DESIGN section 5, honest)
LIMIT_TOL = 1e-6        # within limits: excess <= LIMIT_TOL + LIMIT_TOL * |bound| (DESIGN section 5)


# --- the sample ----------------------------------------------------------------------------------------

def _unlimited_arms(rng: np.random.Generator, dofs: int = 7) -> problems.Arms:
    J = [np.hstack([np.eye(6), rng.normal(0.0, 0.3, (6, dofs - 6))]) + rng.normal(0.0, 0.1, (6, dofs)) for _ in (1, 2)]
    return problems.Arms(J[0], J[1], rng.normal(0.0, 2.0, dofs), rng.normal(0.0, 2.0, dofs),
                         np.full(dofs, np.inf), np.full(dofs, np.inf), scene="contract")


SAMPLE_SETS = ("basic", "trajectory", "force-limited", "torque-limited", "infeasible", "contacts")


@functools.lru_cache(maxsize=1)
def contract_sample() -> dict[str, problems.ProblemSet]:
    """The named problem sets the checks run on (built once, deterministic)."""
    rng = np.random.default_rng(20240601)
    beam = problems.get_set("beam")
    boxes = problems.get_set("random", size=6)
    lift = problems.get_set("lift", rate=10.0)
    with_arms = lambda ps: [p.replace(arms=_unlimited_arms(rng)) for p in ps]
    basic = problems.ProblemSet("contract-basic", with_arms(beam) + with_arms(boxes))
    trajectory = problems.ProblemSet("contract-trajectory", with_arms(lift))

    # Feasible by construction: a box around a known solution f* (a share of 0.3 plus a null-space wrench),
    # tight enough that the minimum-norm answer leaves it.
    force_limited = []
    for k, p in enumerate(list(boxes)[:3]):
        eps = 0.2 * np.abs(p.Y).max() * rng.uniform(-1.0, 1.0, 6)
        f_star = proposed_closed_form(p, 0.3, eps)
        margin = 0.05 * np.abs(f_star).max() * rng.uniform(0.5, 1.5, 12)
        lower, upper = f_star - margin, f_star + margin
        if k == 2:  # one-sided bounds on arm 2
            lower[6:] = -np.inf
        force_limited.append(p.replace(lower=lower, upper=upper, name=f"force-limited-{k}", arms=_unlimited_arms(rng)))
    # Joint-torque limits met by f* with a small margin; no force bounds.
    torque_limited = []
    for k, p in enumerate(list(beam)[:2]):
        f_star = proposed_closed_form(p, 0.4, 0.1 * np.abs(p.Y).max() * rng.uniform(-1.0, 1.0, 6))
        arms = _unlimited_arms(rng)
        tau1, tau2 = arms.joint_torques(f_star)
        arms = problems.Arms(arms.J1, arms.J2, arms.bias1, arms.bias2,
                             np.abs(tau1) * 1.02 + 0.1, np.abs(tau2) * 1.02 + 0.1, scene="contract-limited")
        torque_limited.append(p.replace(arms=arms, name=f"torque-limited-{k}"))
    # Infeasible by hand: the static beam needs F1z + F2z = 98.1 N, but each is at most 40 N.
    upper = np.full(12, np.inf)
    upper[[2, 8]] = 40.0
    infeasible = beam[0].replace(upper=upper, name="infeasible-lift", arms=_unlimited_arms(rng))
    return {
        "contacts": problems.ProblemSet("contract-contacts", [p.replace(arms=_unlimited_arms(rng)) for p in _palms_by_hand()]),
        "basic": basic,
        "trajectory": trajectory,
        "force-limited": problems.ProblemSet("contract-force-limited", force_limited),
        "torque-limited": problems.ProblemSet("contract-torque-limited", torque_limited),
        "infeasible": problems.ProblemSet("contract-infeasible", [infeasible]),
    }


PALMS_SQUEEZE = 19.62  # N: m g / (2 mu) for the 2 kg box with mu = 0.5


def _palms_by_hand() -> list[problems.LoadProblem]:
    """A 2 kg box (0.4 x 0.2 x 0.2 m) pressed between palms at x = -/+0.2 m that push along +-x: static, it
    needs F_t = 9.81 N per palm, so a squeeze of 9.81 / mu. mu = 0.5 as points and as 0.08 m square patches
    (19.62 N); mu = 0.3 with |F_x| <= 30 N < 32.7 N: infeasible."""
    box = dict(mass=2.0, inertia=2.0 / 12.0 * np.diag([0.08, 0.2, 0.2]), r1=[0.2, 0.0, 0.0], r2=[-0.2, 0.0, 0.0])
    up = [0.0, 0.0, 1.0]

    def palms(mu, patch=False):
        size = (0.04, 0.04, up) if patch else ()
        return problems.Contact([1.0, 0.0, 0.0], mu, *size), problems.Contact([-1.0, 0.0, 0.0], mu, *size)

    upper, lower = np.full(12, np.inf), np.full(12, -np.inf)
    upper[[0, 6]], lower[[0, 6]] = 30.0, -30.0
    return [problems.LoadProblem(**box, contacts=palms(0.5), name="palms-points"),
            problems.LoadProblem(**box, contacts=palms(0.5, True), name="palms-patches"),
            problems.LoadProblem(**box, contacts=palms(0.3), lower=lower, upper=upper, name="palms-mu0.3-fmax30")]


def contact_excess(p: problems.LoadProblem, f: np.ndarray) -> tuple[float, float]:
    """The largest excess (N, N·m) of f over the exact contact conditions of p: ``|F_t| - mu f_z`` and, for a
    point contact ``|n_i|``, for a patch the centre-of-pressure and yaw bounds (``problems.contact``)."""
    force, moment = 0.0, 0.0
    for i, c in enumerate(p.contacts):
        fx, fy, fz = c.frame @ f[6 * i:6 * i + 3]
        tx, ty, tz = c.frame @ f[6 * i + 3:6 * i + 6]
        force = max(force, float(np.hypot(fx, fy) - c.mu * fz))
        if c.is_point:
            moment = max(moment, float(np.abs(f[6 * i + 3:6 * i + 6]).max()))
            continue
        X, Y, mu = c.half_x, c.half_y, c.mu
        tau_min = -mu * (X + Y) * fz + abs(Y * fx - mu * tx) + abs(X * fy - mu * ty)
        tau_max = mu * (X + Y) * fz - abs(Y * fx + mu * tx) - abs(X * fy + mu * ty)
        moment = max(moment, abs(tx) - Y * fz, abs(ty) - X * fz, tz - tau_max, tau_min - tz)
    return force, moment


# --- results -------------------------------------------------------------------------------------------

@dataclass(frozen=True)
class CheckResult:
    name: str
    outcome: str  # "pass", "fail" or "skip"
    message: str = ""

    @property
    def passed(self) -> bool:
        return self.outcome == "pass"


class CheckFailed(AssertionError):
    """A check's verdict: the method breaks the contract."""


class CheckSkipped(Exception):
    """The check does not apply (for example an undeclared capability)."""


class _Raised(Exception):
    """The method raised; carries a one-line description with the instance."""


def _describe(exc: BaseException) -> str:
    """``Type: message at file:line``, the line being the innermost one outside the libraries (numpy, ...)."""
    frames = traceback.extract_tb(exc.__traceback__)
    own = [f for f in frames if "site-packages" not in f.filename and not f.filename.startswith("<")]
    frame = (own or frames)[-1] if frames else None
    where = f" at {Path(frame.filename).name}:{frame.lineno}" if frame else ""
    return f"{type(exc).__name__}: {exc}{where}"


# --- the context shared by the checks ------------------------------------------------------------------

@dataclass
class _Context:
    cls: type[Method]
    params: Mapping[str, Any]
    sample: Mapping[str, problems.ProblemSet]
    _cold: dict[str, list[Solution]] = field(default_factory=dict)

    def make(self) -> Method:
        try:
            return self.cls(**self.params)
        except Exception as exc:  # noqa: BLE001
            raise _Raised(f"construction raised {_describe(exc)}") from exc

    def call(self, what: str, fn: Callable[[], Any], p=None) -> Any:
        try:
            return fn()
        except (CheckFailed, CheckSkipped, _Raised):
            raise
        except Exception as exc:  # noqa: BLE001 - the method's bug is the verdict, not a crash
            on = f" on instance {p.name!r}" if p is not None else ""
            raise _Raised(f"{what} raised {_describe(exc)}{on}") from exc

    def solve_fresh(self, ps: problems.ProblemSet, method: Method | None = None) -> list[Solution]:
        """Per-instance answers of a new method object, with ``reset`` at each trajectory start."""
        m = self.make() if method is None else method
        out: list[Solution | None] = [None] * len(ps)
        if len(ps):
            self.call("prepare", lambda: m.prepare(ps[0]), ps[0])
        for _, idx in ps.trajectories():
            self.call("reset", m.reset)
            for i in idx:
                p = ps[int(i)]
                out[int(i)] = self.call("solve", lambda: m.solve(p), p)
        return out  # type: ignore[return-value]

    def cold(self, set_name: str) -> list[Solution]:
        if set_name not in self._cold:
            self._cold[set_name] = self.solve_fresh(self.sample[set_name])
        return self._cold[set_name]

    def declares(self, capability: str) -> bool:
        return capability in self.cls.capabilities


def _same_f(a: np.ndarray, b: np.ndarray) -> float:
    """Largest difference relative to max(1, |a|_inf); NaN positions must agree (else inf)."""
    a, b = np.asarray(a, dtype=float), np.asarray(b, dtype=float)
    if a.shape != b.shape or not np.array_equal(np.isnan(a), np.isnan(b)):
        return np.inf
    ok = ~np.isnan(a)
    if not ok.any():
        return 0.0
    return float(np.abs(a[ok] - b[ok]).max() / max(1.0, np.abs(a[ok]).max()))


def _compare(label: str, ps, first, second, tol: float = SAME_TOL) -> str:
    worst = 0.0
    for i, p in enumerate(ps):
        a, b = first[i], second[i]
        if a.status != b.status:
            raise CheckFailed(f"{label}: instance {p.name!r} has status {a.status!r} vs {b.status!r}")
        d = _same_f(a.f, b.f)
        if not d <= tol:
            raise CheckFailed(f"{label}: instance {p.name!r} differs by {d:.3g} (relative) > {tol:g}")
        worst = max(worst, d)
    return f"{len(ps)} instances equal to {tol:g} (largest relative difference {worst:.3g})"


def residual(p, f) -> float:
    """DESIGN section 5 ``residual`` of ``L f = Y``."""
    r = p.L @ f - p.Y
    return max(np.abs(r[:3]).max() / max(1.0, np.abs(p.Y[:3]).max()),
               np.abs(r[3:]).max() / max(1.0, np.abs(p.Y[3:]).max()))


def _excess(value: np.ndarray, lower: np.ndarray, upper: np.ndarray) -> np.ndarray:
    """Excess over the limits minus the tolerance (> 0 means outside)."""
    with np.errstate(invalid="ignore"):
        over = np.where(np.isfinite(upper), value - upper - LIMIT_TOL * (1 + np.abs(upper)), -np.inf)
        under = np.where(np.isfinite(lower), lower - value - LIMIT_TOL * (1 + np.abs(lower)), -np.inf)
    return np.maximum(over, under)


# --- the checks ----------------------------------------------------------------------------------------

@dataclass(frozen=True)
class Check:
    name: str
    description: str
    run: Callable[[_Context], str]
    needs_instance: bool = True  # skipped when the method cannot even be constructed


CHECKS: list[Check] = []


def check(name: str, description: str, needs_instance: bool = True):
    def register(fn):
        CHECKS.append(Check(name, description, fn, needs_instance))
        return fn
    return register


@check("class", "class attributes: name, one-line summary, parameters, known capabilities, requires", False)
def _check_class(ctx: _Context) -> str:
    problems_found = registry.class_problems(ctx.cls)
    if problems_found:
        raise CheckFailed("; ".join(problems_found))
    return f"name {ctx.cls.name!r}, capabilities {', '.join(sorted(ctx.cls.capabilities)) or 'none'}"


@check("requires", "every module in requires imports", False)
def _check_requires(ctx: _Context) -> str:
    reason = registry.requirement_problem(ctx.cls)
    if reason:
        raise CheckFailed(reason)
    return ", ".join(ctx.cls.requires) or "no optional dependencies"


@check("configure", "constructs with these parameters; strings parse to the default's type; unknown names rejected", False)
def _check_configure(ctx: _Context) -> str:
    m = ctx.make()
    if not isinstance(m.key, str) or not m.key.startswith(ctx.cls.name):
        raise CheckFailed(f"key {m.key!r} does not start with the name {ctx.cls.name!r}")
    try:
        ctx.cls(no_such_parameter_xyz=1)
    except MethodError as exc:
        missing = [k for k in ctx.cls.parameters if k not in str(exc)]
        if missing:
            raise CheckFailed(f"the error for an unknown parameter does not list {', '.join(missing)}: {exc}")
    except Exception as exc:  # noqa: BLE001
        raise CheckFailed(f"an unknown parameter raised {type(exc).__name__}, not MethodError: {exc}")
    else:
        raise CheckFailed("an unknown parameter was accepted")
    parsed = 0
    for key, default in ctx.cls.parameters.items():
        if type(default) not in (bool, int, float, str):
            continue
        text = str(default)
        value = ctx.call(f"configuring {key}={text!r}", lambda: ctx.cls(**{key: text}).params[key])
        if type(value) is not type(default) or value != default:
            raise CheckFailed(f"parameter {key}: the string {text!r} became {value!r}, not the default {default!r}")
        parsed += 1
    return f"key {m.key!r}; {parsed} parameter(s) parsed from their string form"


@check("solve", "solve returns a Solution: f (12,), finite when solved, a known status, eps (6,) or None")
def _check_solve(ctx: _Context) -> str:
    counts: dict[str, int] = {}
    for set_name in SAMPLE_SETS:
        ps = ctx.sample[set_name]
        for p, sol in zip(ps, ctx.cold(set_name)):
            if not isinstance(sol, Solution):
                raise CheckFailed(f"instance {p.name!r}: solve returned {type(sol).__name__}, not Solution")
            if sol.f.shape != (12,):
                raise CheckFailed(f"instance {p.name!r}: f has shape {sol.f.shape}, not (12,)")
            if sol.status not in STATUSES:
                raise CheckFailed(f"instance {p.name!r}: unknown status {sol.status!r}")
            if sol.status == "solved" and not np.isfinite(sol.f).all():
                raise CheckFailed(f"instance {p.name!r}: status solved but f is not finite: {sol.f}")
            if sol.eps is not None and sol.eps.shape != (6,):
                raise CheckFailed(f"instance {p.name!r}: eps has shape {sol.eps.shape}, not (6,)")
            if not isinstance(sol.info, dict) or not isinstance(sol.message, str):
                raise CheckFailed(f"instance {p.name!r}: info must be a dict and message a str")
            counts[sol.status] = counts.get(sol.status, 0) + 1
    total = sum(counts.values())
    return f"{total} answers: " + ", ".join(f"{n} {s}" for s, n in sorted(counts.items()))


@check("residual", f"every solved answer satisfies L f = Y (relative residual <= {RESIDUAL_TOL:g})")
def _check_residual(ctx: _Context) -> str:
    worst, count = 0.0, 0
    for set_name in SAMPLE_SETS:  # the instances of the solve check: both count the same solved answers
        for p, sol in zip(ctx.sample[set_name], ctx.cold(set_name)):
            if sol.status != "solved":
                continue
            res = residual(p, sol.f)
            if not res <= RESIDUAL_TOL:
                raise CheckFailed(f"instance {p.name!r}: status solved but residual {res:.3g} > {RESIDUAL_TOL:g}")
            worst, count = max(worst, res), count + 1
    if not count:
        raise CheckFailed("no instance of the sample was solved")
    return f"{count} solved answers, largest residual {worst:.3g}"


@check("determinism", "two fresh objects give the same answers")
def _check_determinism(ctx: _Context) -> str:
    ps = ctx.sample["basic"]
    return _compare("a second run", ps, ctx.cold("basic"), ctx.solve_fresh(ps))


@check("reset", "reset() after a trajectory restores the answers of a fresh object")
def _check_reset(ctx: _Context) -> str:
    m = ctx.make()
    ctx.solve_fresh(ctx.sample["trajectory"], m)
    basic = ctx.sample["basic"]
    again = []
    for p in basic:
        ctx.call("reset", m.reset)
        again.append(ctx.call("solve", lambda: m.solve(p), p))
    return _compare("after reset", basic, ctx.cold("basic"), again)


@check("state", "warm_start: reset restores the cold answer anywhere on a trajectory; "
                "otherwise answers do not depend on earlier solves")
def _check_state(ctx: _Context) -> str:
    traj = ctx.sample["trajectory"]
    cold = [ctx.solve_fresh(traj[[i]])[0] for i in range(len(traj))]
    if ctx.declares("warm_start"):
        points = sorted({1, len(traj) // 2, len(traj) - 1})
        m = ctx.make()
        resumed = []
        for i in range(len(traj)):
            if i in points:
                ctx.call("reset", m.reset)
                resumed.append(ctx.call("solve", lambda: m.solve(traj[i]), traj[i]))
                continue
            ctx.call("solve", lambda: m.solve(traj[i]), traj[i])
        msg = _compare("reset mid-trajectory", traj[points], [cold[i] for i in points], resumed)
        return f"warm_start declared; {msg}"
    warm = ctx.cold("trajectory")
    try:
        msg = _compare("solved in sequence vs alone", traj, cold, warm)
    except CheckFailed as exc:
        raise CheckFailed(f"{exc}; the answer depends on earlier solves but 'warm_start' is not declared") from None
    return f"no warm_start; {msg}"


@check("batch", f"solve_batch equals per-instance solve to {SAME_TOL:g}; 'batch' declared => solve_batch is its own")
def _check_batch(ctx: _Context) -> str:
    if ctx.declares("batch") and getattr(ctx.cls.solve_batch, "__qualname__", "") == Method.solve_batch.__qualname__:
        raise CheckFailed("'batch' is declared but solve_batch is the base class's loop over solve")
    messages = []
    for set_name in ("basic", "trajectory"):
        ps = ctx.sample[set_name]
        m = ctx.make()
        batch = ctx.call("solve_batch", lambda: m.solve_batch(ps))
        if not isinstance(batch, BatchSolution):
            raise CheckFailed(f"solve_batch returned {type(batch).__name__}, not BatchSolution")
        if batch.f.shape != (len(ps), 12) or batch.status.shape != (len(ps),):
            raise CheckFailed(f"solve_batch on {len(ps)} instances gave f {batch.f.shape}, status {batch.status.shape}")
        messages.append(f"{set_name}: " + _compare("solve_batch vs solve", ps, ctx.cold(set_name),
                                                   [batch[i] for i in range(len(ps))]))
    return "; ".join(messages)


@check("force-limits", "'force_limits' declared => solved and within the bounds of instances feasible by construction")
def _check_force_limits(ctx: _Context) -> str:
    if not ctx.declares("force_limits"):
        raise CheckSkipped("'force_limits' not declared")
    ps = ctx.sample["force-limited"]
    for p, sol in zip(ps, ctx.cold("force-limited")):
        if sol.status != "solved":
            raise CheckFailed(f"instance {p.name!r} is feasible by construction but the status is {sol.status!r}: "
                              f"{sol.message}")
        excess = _excess(sol.f, p.lower, p.upper)
        if (excess > 0).any():
            j = int(np.argmax(excess))
            raise CheckFailed(f"instance {p.name!r}: f[{j}] = {sol.f[j]:.6g} outside [{p.lower[j]:.6g}, {p.upper[j]:.6g}]")
    return f"{len(ps)} instances within their bounds"


@check("torque-limits", "'torque_limits' declared => joint torques within tau_max on instances feasible by construction")
def _check_torque_limits(ctx: _Context) -> str:
    if not ctx.declares("torque_limits"):
        raise CheckSkipped("'torque_limits' not declared")
    ps = ctx.sample["torque-limited"]
    for p, sol in zip(ps, ctx.cold("torque-limited")):
        if sol.status != "solved":
            raise CheckFailed(f"instance {p.name!r} is feasible by construction but the status is {sol.status!r}: "
                              f"{sol.message}")
        tau = np.concatenate(p.arms.joint_torques(sol.f))
        tau_max = np.concatenate([p.arms.tau_max1, p.arms.tau_max2])
        excess = _excess(tau, -tau_max, tau_max)
        if (excess > 0).any():
            j = int(np.argmax(excess))
            raise CheckFailed(f"instance {p.name!r}: joint {j} torque {tau[j]:.6g} beyond +-{tau_max[j]:.6g}")
    return f"{len(ps)} instances within their joint-torque limits"


@check("contacts", "'contacts' declared => the palms built by hand: solved in the friction cones, squeezing "
                   f"with at least {PALMS_SQUEEZE} N per palm; the palms that no squeeze can hold are not 'solved'")
def _check_contacts(ctx: _Context) -> str:
    if not ctx.declares("contacts"):
        raise CheckSkipped("'contacts' not declared (the answers' slips are shown by the metrics)")
    ps = ctx.sample["contacts"]
    worst = 0.0
    for p, sol in zip(ps, ctx.cold("contacts")):
        feasible = p.name != "palms-mu0.3-fmax30"
        if not feasible:
            if sol.status == "solved":
                raise CheckFailed(f"instance {p.name!r} needs a squeeze of 32.7 N within |F_x| <= 30 N, yet the "
                                  f"status is 'solved' (F_x = {sol.f[0]:.6g}, {sol.f[6]:.6g} N)")
            continue
        if sol.status != "solved":
            raise CheckFailed(f"instance {p.name!r} is feasible by hand but the status is {sol.status!r}: {sol.message}")
        force, moment = contact_excess(p, sol.f)
        scale = PALMS_SQUEEZE
        if force > LIMIT_TOL * (1 + scale) or moment > LIMIT_TOL * (1 + scale):
            raise CheckFailed(f"instance {p.name!r}: the answer leaves the friction cone by {force:.3g} N "
                              f"(moment conditions by {moment:.3g} N·m)")
        squeeze = min(sol.f[0], -sol.f[6])
        if squeeze < PALMS_SQUEEZE * (1 - LIMIT_TOL):
            raise CheckFailed(f"instance {p.name!r}: a palm presses with {squeeze:.6g} N < {PALMS_SQUEEZE} N "
                              "(m g / (2 mu)) and still claims to hold the box")
        worst = max(worst, force, moment)
    note = "the unholdable palms " + ("reported infeasible" if ctx.cold("contacts")[-1].status == "infeasible"
                                      else f"not solved ({ctx.cold('contacts')[-1].status})")
    return f"2 palm grasps within the friction cones (largest excess {worst:.3g}); {note}"


@check("infeasibility", "'infeasibility' declared => the infeasible instance is reported infeasible; "
                        "no 'infeasible' status on feasible instances, nor without the capability")
def _check_infeasibility(ctx: _Context) -> str:
    for set_name in ("basic", "trajectory", "force-limited", "torque-limited"):
        for p, sol in zip(ctx.sample[set_name], ctx.cold(set_name)):
            if sol.status == "infeasible" and set_name != "basic":
                raise CheckFailed(f"instance {p.name!r} is feasible by construction but reported infeasible")
    statuses = [s.status for name in ctx.sample for s in ctx.cold(name)]
    if not ctx.declares("infeasibility"):
        if "infeasible" in statuses:
            raise CheckFailed("status 'infeasible' returned but the capability 'infeasibility' is not declared")
        raise CheckSkipped("'infeasibility' not declared (and never claimed)")
    sol = ctx.cold("infeasible")[0]
    if sol.status != "infeasible":
        raise CheckFailed(f"the beam with F1z, F2z <= 40 N (needs 98.1 N) got status {sol.status!r}, not infeasible")
    return "the infeasible instance is reported infeasible; no feasible one is"


# --- running -------------------------------------------------------------------------------------------

def _target(method) -> tuple[type[Method], dict[str, Any]]:
    if inspect.isclass(method):
        return method, {}
    if isinstance(method, Method):
        return type(method), dict(method.params)
    if isinstance(method, str):
        name, grid = registry.parse(method)
        if any(len(v) != 1 for v in grid.values()):
            raise MethodError(f"method {method!r} is a grid; check one configuration at a time")
        return entry_class(name), {k: v[0] for k, v in grid.items()}
    raise MethodError(f"contract: {method!r} is neither a Method subclass, a Method nor a method string")


def entry_class(name: str) -> type[Method]:
    """The class registered as ``name`` even when it is unavailable (the suite then says why)."""
    entry = registry.entry(name)
    if entry.cls is None:
        raise MethodError(f"method {name!r} cannot be checked: {entry.reason}")
    return entry.cls


def run_contract(method, params: Mapping[str, Any] | None = None,
                 sample: Mapping[str, problems.ProblemSet] | None = None) -> list[CheckResult]:
    """Run every check against ``method`` (a Method subclass, a configured instance or a method string);
    ``params`` configure a class. Never raises because of the method."""
    cls, base_params = _target(method)
    ctx = _Context(cls, {**base_params, **dict(params or {})}, sample or contract_sample())
    results = []
    blocked = ""
    for chk in CHECKS:
        if blocked and chk.needs_instance:
            results.append(CheckResult(chk.name, "skip", blocked))
            continue
        try:
            message = chk.run(ctx)
            results.append(CheckResult(chk.name, "pass", message or ""))
        except CheckSkipped as exc:
            results.append(CheckResult(chk.name, "skip", str(exc)))
        except (CheckFailed, _Raised) as exc:
            results.append(CheckResult(chk.name, "fail", str(exc)))
        except Exception as exc:  # noqa: BLE001 - a broken method must not stop the suite
            results.append(CheckResult(chk.name, "fail", f"raised {_describe(exc)}"))
        if chk.name in ("class", "requires", "configure") and results[-1].outcome == "fail":
            blocked = f"not run: check '{chk.name}' failed"
    return results


def assert_contract(method, params: Mapping[str, Any] | None = None) -> list[CheckResult]:
    """``run_contract`` for pytest: raise ``AssertionError`` listing every failed check."""
    results = run_contract(method, params)
    failed = [r for r in results if r.outcome == "fail"]
    if failed:
        raise AssertionError("method contract broken:\n" + "\n".join(f"  {r.name}: {r.message}" for r in failed))
    return results


def format_results(title: str, results: list[CheckResult]) -> str:
    width = max(len(c.name) for c in CHECKS)
    lines = [title]
    for r in results:
        lines.append(f"  {r.outcome.upper():4s}  {r.name:<{width}}  {r.message}")
    counts = {o: sum(r.outcome == o for r in results) for o in ("pass", "fail", "skip")}
    lines.append(f"  {counts['pass']} passed, {counts['fail']} failed, {counts['skip']} skipped")
    return "\n".join(lines)
