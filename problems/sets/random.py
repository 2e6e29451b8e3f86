"""``random``: a few thousand random box-shaped objects held on opposite faces.

Each instance: a solid box of 1-20 kg with sides of 0.1-1.0 m in a uniformly random orientation (K from the
box dimensions, rotated into the world frame); the two grasps on the centres of two opposite faces, each
moved within its face by up to 30 % of the face's sides; 30 % of the instances static, the rest moving
(linear acceleration ~ N(0, 1.5^2) m/s^2, angular velocity ~ N(0, 1) rad/s and angular acceleration
~ N(0, 2^2) rad/s^2 per component). Each arm i has symmetric bounds on its three force components,
|F_ij| <= u_i m g, and on its three wrist-torque components, |n_ij| <= v_i m g |r_i|, with the capacity
factors u_i, v_i drawn per instance from the ranges in ``BOUND_RULE``. The rule was tuned so that in the
reference optimum about a quarter of the instances have an active bound and a few percent are
infeasible; the measured fractions are in the set's metadata (``fractions``).
"""

from __future__ import annotations

import sys
import threading

import numpy as np

from ..instance import ProblemError, ProblemSet
from . import box_inertia, rng_for

NAME = "random"
DESCRIPTION = "random boxes (1-20 kg, 0.1-1 m), grasps on opposite faces, static and moving, per-arm bounds"
OPTIONS = {"size": 2000}
DEFAULT = True

G = 9.81
STATIC_FRACTION = 0.3
BOUND_RULE = {"force_factor": (0.4, 1.4), "torque_factor": (0.05, 0.8)}

# Measured on the reference optimum of the default set (bench.reference), size 2000: fractions of all
# instances that are feasible with a limit active at the optimum, and that are certified infeasible.
FRACTIONS = {"active": 0.2835, "infeasible": 0.039, "flagged": 0.0, "measured_by": "ldbench.bench.grade.reference"}


def random_rotation(rng: np.random.Generator) -> np.ndarray:
    """A uniformly distributed rotation matrix (normalised Gaussian quaternion)."""
    q = rng.standard_normal(4)
    w, x, y, z = q / np.linalg.norm(q)
    return np.array([
        [1 - 2 * (y * y + z * z), 2 * (x * y - z * w), 2 * (x * z + y * w)],
        [2 * (x * y + z * w), 1 - 2 * (x * x + z * z), 2 * (y * z - x * w)],
        [2 * (x * z - y * w), 2 * (y * z + x * w), 1 - 2 * (x * x + y * y)],
    ])


def count(size: int) -> int:
    """The number of instances ``build(size)`` makes."""
    return size


# One instance's random numbers, in the set's fixed order of draws (every instance consumes the stream in
# this order, so instance k depends on the draws of instances 0 .. k-1 too):
#   mass ~ U(1, 20), dims ~ U(0.1, 1)^3, the rotation's quaternion ~ N(0, 1)^4, the grasp axis ~ {0, 1, 2},
#   the two grasps' offsets ~ U(-0.3, 0.3)^2 each, moving iff U(0, 1) >= STATIC_FRACTION, then (moving
#   only) accel ~ N(0, 1.5^2)^3, omega ~ N(0, 1)^3, alpha ~ N(0, 2^2)^3, and u ~ U(BOUND_RULE
#   force_factor)^2, v ~ U(torque_factor)^2.
# Only the draws are made in sequence: the uniform ones are kept as the doubles U[0, 1) they consume (numpy's
# uniform(low, high) is low + (high - low) * U, applied afterwards to whole columns), the normals as numpy's
# ziggurat makes them (N(0, s^2) is 0 + s * N(0, 1)), the axis as numpy's bounded integer (one 32-bit half of
# a buffered 64-bit output, Lemire's rejection). Two ways make them, both consuming the stream as numpy's
# Generator does and leaving it in the same state (tests/test_random_set.py checks both against each other):
# a few numpy calls per instance (``_consume_numpy``), or one call of a numba kernel per piece over the
# same bit generator (``_consume_rows``, numba's Generator methods), about 30 times faster once loaded.
_UNIFORMS = (("mass", 1.0, 20.0, 1), ("dims", 0.1, 1.0, 3), ("offsets", -0.3, 0.3, 4), ("moving", 0.0, 1.0, 1),
             ("u", *BOUND_RULE["force_factor"], 2), ("v", *BOUND_RULE["torque_factor"], 2))
_MOTION_SCALES = (1.5, 1.0, 2.0)  # standard deviations of accel, omega, alpha (per component)
# The kernel is used where numba is imported already (as in every process of a run: the method registry
# imports it; loading the kernel then costs about half a second, once per process) or for draws of at least
# KERNEL_FROM instances, which repay importing numba. KERNEL = True or False forces one way (benchmarks).
KERNEL_FROM = 100_000
KERNEL: bool | None = None
_KERNEL = None


def _consume_rows(rng, n, keep, static_fraction, uniforms, quaternion, axis, motion):  # pragma: no cover
    """The draws of ``n`` instances, one at a time (compiled by numba in ``_kernel``): instance j goes to row
    j when ``keep``, otherwise every instance to row 0 (only consumed)."""
    for j in range(n):
        row = j if keep else 0
        for k in range(4):  # mass, dims
            uniforms[row, k] = rng.random()
        for k in range(4):
            quaternion[row, k] = rng.standard_normal()
        axis[row] = rng.integers(0, 3)
        for k in range(4, 9):  # offsets, moving
            uniforms[row, k] = rng.random()
        if uniforms[row, 8] >= static_fraction:  # moving: U(0, 1) is 0 + 1 * U
            for k in range(9):
                motion[row, k] = rng.standard_normal()
        for k in range(9, 13):  # u, v
            uniforms[row, k] = rng.random()


def _consume_numpy(rng, n, keep, static_fraction, uniforms, quaternion, axis, motion) -> None:
    """The draws of ``_consume_rows`` with numpy's own calls (the u, v of one instance and the mass, dims of
    the next in one call: ``random(k)`` consumes k doubles as k single draws do)."""
    random, normal, integers = rng.random, rng.standard_normal, rng.integers
    block = random(4) if n else None
    for j in range(n):
        row = j if keep else 0
        quaternion[row] = normal(4)
        axis[row] = integers(3)
        middle = random(5)
        if middle[4] >= static_fraction:
            motion[row] = normal(9)
        tail = random(4 if j == n - 1 else 8)
        if keep:
            uniforms[row, 0:4], uniforms[row, 4:9], uniforms[row, 9:13] = block, middle, tail[:4]
        block = tail[4:]


def _kernel():
    """``_consume_rows`` compiled (once per machine, then loaded from numba's cache)."""
    global _KERNEL
    if _KERNEL is None:
        from numba import njit

        _KERNEL = njit(cache=True, nogil=True)(_consume_rows)
    return _KERNEL


def _consume(rng: np.random.Generator, n: int, keep: bool, kernel: bool | None = None):
    """Draw the random numbers of ``n`` instances from ``rng``: kept (uniform doubles (n, 13), quaternions
    (n, 4), axes (n,), motion normals (n, 9), zero for a static instance) or only consumed. ``kernel``: draw
    with the numba kernel (True) or numpy's calls (False); None chooses (``KERNEL_FROM``)."""
    rows = n if keep else 1
    uniforms, quaternion = np.empty((rows, 13)), np.empty((rows, 4))
    axis, motion = np.empty(rows, dtype=np.int64), np.zeros((rows, 9))
    if kernel is None:
        kernel = KERNEL if KERNEL is not None else n >= KERNEL_FROM or (n > 0 and "numba" in sys.modules)
    draw = _consume_numpy
    if kernel:
        try:
            draw = _kernel()
        except ImportError:  # numba missing: numpy's calls make the same draws
            pass
    if n:
        draw(rng, n, keep, STATIC_FRACTION, uniforms, quaternion, axis, motion)
    return uniforms, quaternion, axis, motion


def _state_token(size: int, start: int, rng: np.random.Generator) -> dict:
    return {"set": NAME, "size": size, "start": start, "bit_generator": rng.bit_generator.state}


def _check_size(size) -> None:
    if size < 1:
        raise ProblemError(f"set 'random': option size={size!r} breaks the rule size >= 1")


# The generator's states this process has passed (at the starts and ends of the pieces it built and the
# starts it walked to), by size: a piece without a state starts from the nearest one at or before its
# start, so that pieces handed out in order cost their own instances and the gap since the last one.
_CHECKPOINTS: dict[int, dict[int, dict]] = {}
_CHECKPOINTS_PER_SIZE, _CHECKPOINT_SIZES = 1024, 4
_CHECKPOINT_LOCK = threading.Lock()


def _remember(size: int, at: int, rng: np.random.Generator) -> None:
    state = rng.bit_generator.state
    with _CHECKPOINT_LOCK:
        if size not in _CHECKPOINTS and len(_CHECKPOINTS) >= _CHECKPOINT_SIZES:
            _CHECKPOINTS.pop(next(iter(_CHECKPOINTS)))
        known = _CHECKPOINTS.setdefault(size, {})
        if at not in known and len(known) >= _CHECKPOINTS_PER_SIZE:
            known.pop(next(iter(known)))  # the oldest
        known[at] = state


def _walk_to(start: int, size: int) -> np.random.Generator:
    """The set's generator before instance ``start``: from the nearest state this process has passed at or
    before ``start`` (or the seed), the instances between drawn and dropped."""
    rng = rng_for(NAME, {"size": size})
    with _CHECKPOINT_LOCK:
        known = _CHECKPOINTS.get(size, {})
        at = max((k for k in known if k <= start), default=0)
        state = known.get(at)
    if state is not None:
        rng.bit_generator.state = state
    if start > at:
        _consume(rng, start - at, keep=False)
        _remember(size, start, rng)
    return rng


def stream_states(starts, size: int = OPTIONS["size"]) -> list[dict]:
    """The generator's state before instance ``start`` of ``build(size)``, for each of ``starts``, from
    one walk of the stream that only draws (about 0.15 us per instance with the kernel; nothing is
    computed). A state goes to ``build_slice(start, stop, size, state=...)`` (a small picklable dict that
    names its set, size and start), so that a piece is built in time proportional to its length wherever it
    starts."""
    _check_size(size)
    starts = [int(s) for s in starts]
    bad = [s for s in starts if not 0 <= s <= size]
    if bad:
        raise ProblemError(f"set 'random': start {bad[0]!r} breaks the rule 0 <= start <= {size} (size)")
    states, rng, at = {}, None, 0
    for start in sorted(set(starts)):
        if rng is None:
            rng = _walk_to(start, size)
        else:
            _consume(rng, start - at, keep=False)
        at = start
        states[start] = _state_token(size, start, rng)
    return [states[s] for s in starts]


def _generator_at(start: int, size: int, state: dict | None) -> np.random.Generator:
    if state is None:
        return _walk_to(start, size)
    rng = rng_for(NAME, {"size": size})
    if not isinstance(state, dict) or set(state) != {"set", "size", "start", "bit_generator"}:
        raise ProblemError(f"set 'random': state {state!r:.80} breaks the rule: a state from stream_states")
    if (state["set"], state["size"], state["start"]) != (NAME, size, start):
        raise ProblemError(f"set 'random': state of ({state['set']!r}, size={state['size']!r}, "
                           f"start={state['start']!r}) is given for (size={size!r}, start={start!r}); the rule is "
                           f"the state stream_states returns for that start")
    try:
        rng.bit_generator.state = state["bit_generator"]
    except (TypeError, ValueError, KeyError) as exc:
        raise ProblemError(f"set 'random': state {state['bit_generator']!r:.80} is not a state of the set's "
                           f"generator ({exc})") from None
    return rng


def _uniform_columns(doubles: np.ndarray) -> dict[str, np.ndarray]:
    """The uniform draws as numpy's ``uniform(low, high)`` makes them: low + (high - low) * U[0, 1)."""
    out, k = {}, 0
    for name, low, high, width in _UNIFORMS:
        out[name] = low + (high - low) * doubles[:, k:k + width]
        k += width
    return out


def _rotations(q: np.ndarray) -> np.ndarray:
    """``random_rotation`` of each row's quaternion, operation for operation (the norm is the BLAS dot
    ``np.linalg.norm`` takes: ``matmul`` of a row by a column calls it once per row)."""
    norm = np.sqrt(np.matmul(q[:, None, :], q[:, :, None])[:, 0, 0])
    w, x, y, z = (q / norm[:, None]).T
    R = np.empty((len(q), 3, 3))
    R[:, 0, 0], R[:, 0, 1], R[:, 0, 2] = 1 - 2 * (y * y + z * z), 2 * (x * y - z * w), 2 * (x * z + y * w)
    R[:, 1, 0], R[:, 1, 1], R[:, 1, 2] = 2 * (x * y + z * w), 1 - 2 * (x * x + z * z), 2 * (y * z - x * w)
    R[:, 2, 0], R[:, 2, 1], R[:, 2, 2] = 2 * (x * z - y * w), 2 * (y * z + x * w), 1 - 2 * (x * x + y * y)
    return R


def _norms(r: np.ndarray) -> np.ndarray:
    """|r| per row as ``math.sqrt(r.dot(r))`` (the BLAS dot, once per row)."""
    return np.sqrt(np.matmul(r[:, None, :], r[:, :, None])[:, 0, 0])


def _names(start: int, stop: int, size: int) -> np.ndarray:
    """The names ``f"random-{k:05d}"`` of instances ``start`` to ``stop - 1`` as one array of the width
    ``np.array(names, dtype=str)`` gives the whole set's names (so that a piece is the cut of the whole, its
    column's dtype included), written as code points."""
    prefix = np.array(list(NAME + "-")).view(np.uint32)
    powers = 10 ** np.arange(1, 19)
    width = len(prefix) + max(5, len(str(size - 1)))
    k = np.arange(start, stop)
    digits = np.maximum(5, np.searchsorted(powers, k, side="right") + 1)  # of k, at least 5 (zero-padded)
    exponent = digits[:, None] - 1 - np.arange(width - len(prefix))  # of each place, < 0 past the last digit
    places = ord("0") + k[:, None] // 10 ** np.maximum(exponent, 0) % 10
    points = np.empty((len(k), width), dtype=np.uint32)
    points[:, :len(prefix)] = prefix
    points[:, len(prefix):] = np.where(exponent >= 0, places, 0)  # code point 0 ends a shorter name
    return points.view(f"<U{width}").reshape(len(k))


def build(size: int) -> ProblemSet:
    return build_slice(0, size, size)


def build_slice(start: int, stop: int, size: int, state: dict | None = None) -> ProblemSet:
    """Instances ``start`` to ``stop - 1`` of ``build(size)``, bit for bit. Without ``state`` the random
    numbers of the instances before ``start`` are drawn and dropped (about 0.15 us per instance with the
    kernel), from the nearest state this process has passed before; with the ``state`` that ``stream_states``
    returns for ``start`` the piece costs only its own instances. Every product is the one the per-instance
    rule computes (the same BLAS calls, row by row, and the same elementwise operations in the same order),
    so the instances are bit-identical to it."""
    _check_size(size)
    rng = _generator_at(start, size, state)
    n = stop - start
    doubles, quaternion, axis, normals = _consume(rng, n, keep=True)
    if n and state is None:  # a state from the caller is not kept: only states this process walked to
        _remember(size, stop, rng)
    draws = _uniform_columns(doubles)
    mass, dims, offsets = draws["mass"][:, 0], draws["dims"], draws["offsets"]
    moving_rows = draws["moving"][:, 0] >= STATIC_FRACTION
    u, v = draws["u"], draws["v"]
    R = _rotations(quaternion)
    rows = np.arange(n)
    others = np.array([[1, 2], [0, 2], [0, 1]])[axis]
    grasps = []
    for side, offset in zip((-1.0, 1.0), (offsets[:, 0:2], offsets[:, 2:4])):
        p = np.zeros((n, 3))
        p[rows, axis] = side * dims[rows, axis] / 2
        for k in range(2):
            p[rows, others[:, k]] = offset[:, k] * dims[rows, others[:, k]]
        grasps.append(np.matmul(R, p[:, :, None])[:, :, 0])
    r1, r2 = -grasps[0], -grasps[1]
    # |F_ij| <= u_i m g, |n_ij| <= v_i m g |r_i|
    upper = np.empty((n, 12))
    upper[:, 0:3] = (u[:, 0] * mass * G)[:, None]
    upper[:, 3:6] = (v[:, 0] * mass * G * _norms(r1))[:, None]
    upper[:, 6:9] = (u[:, 1] * mass * G)[:, None]
    upper[:, 9:12] = (v[:, 1] * mass * G * _norms(r2))[:, None]
    body = box_inertia(mass, dims)
    cols = {"mass": mass, "inertia": np.matmul(np.matmul(R, body), R.transpose(0, 2, 1)), "r1": r1, "r2": r2}
    for k, key in enumerate(("accel", "omega", "alpha")):
        cols[key] = np.zeros((n, 3))
        cols[key][moving_rows] = 0.0 + _MOTION_SCALES[k] * normals[moving_rows, 3 * k:3 * k + 3]
    cols["upper"], cols["lower"] = upper, -upper
    cols["set"] = np.full(n, NAME)
    cols["name"] = _names(start, stop, size)
    cols["family"] = np.where(moving_rows, "moving", "static")
    meta = {"construction": {"static_fraction": STATIC_FRACTION, **{k: list(v) for k, v in BOUND_RULE.items()},
                             "force_bound": "|F_ij| <= u_i m g", "torque_bound": "|n_ij| <= v_i m g |r_i|"}}
    if FRACTIONS is not None and size == OPTIONS["size"]:
        meta["fractions"] = dict(FRACTIONS)
    else:
        meta["fractions"] = "computed by bench.reference once the reference optimum exists"
    return ProblemSet.from_arrays(NAME, cols, meta=meta)
