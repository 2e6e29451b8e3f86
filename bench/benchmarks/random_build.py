"""Time the building of ``random[size=N]``: the whole set, the walk of its stream (``stream_states``), and a
piece at a late start with and without its state, each with both ways of drawing; medians of repeated runs
in one process.

    python -m ldbench.bench.benchmarks.random_build --sizes 20000 200000 --repeat 5
    git show REV:problems/sets/random.py > /tmp/random_old.py
    python -m ldbench.bench.benchmarks.random_build --sizes 20000 --against /tmp/random_old.py

``--against FILE`` loads another version of the set's module (for example an older revision's) and times
its ``build`` beside this one, alternating the two, after checking that both give the same columns bit for
bit. Times per instance, in microseconds; the first call of each is a warm-up and is not counted.
"""

from __future__ import annotations

import argparse
import importlib.util
import statistics
import time

import numpy as np

from ldbench import problems
from ldbench.problems.sets import random as random_set


def _load(path: str):
    spec = importlib.util.spec_from_file_location("ldbench.problems.sets._random_against", path)
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


def _same(a, b) -> bool:
    if hasattr(a, "keys"):
        return set(a) == set(b) and all(_same(a[k], b[k]) for k in a)
    a, b = np.asarray(a), np.asarray(b)
    return a.dtype == b.dtype and a.shape == b.shape and a.tobytes() == b.tobytes()


def _forget() -> None:
    """Drop the generator states the set's module remembers, so that a walk starts from the seed."""
    random_set._CHECKPOINTS.clear()


def _median_us(call, n: int, repeat: int) -> float:
    call()
    times = []
    for _ in range(repeat):
        t = time.perf_counter()
        call()
        times.append(time.perf_counter() - t)
    return statistics.median(times) / max(n, 1) * 1e6


def main(argv=None) -> None:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--sizes", type=int, nargs="+", default=[20_000, 200_000])
    p.add_argument("--repeat", type=int, default=5)
    p.add_argument("--piece", type=int, default=250, help="instances of the late piece")
    p.add_argument("--against", metavar="FILE", help="another version of problems/sets/random.py to time beside")
    args = p.parse_args(argv)
    other = _load(args.against) if args.against else None
    print("us per instance (of the set; of the piece for the late piece); kernel: the numba kernel draws, "
          "numpy: numpy's calls per instance")
    print(f"{'size':>9} {'way':>6} {'build':>7} {'walk':>6} {'piece+state':>12} {'piece':>9}")
    for size in args.sizes:
        start = size - args.piece
        for kernel in (True, False):
            random_set.KERNEL = kernel
            build = _median_us(lambda: random_set.build(size), size, args.repeat)
            walk = _median_us(lambda: _forget() or random_set.stream_states([size], size=size), size, args.repeat)
            (state,) = random_set.stream_states([start], size=size)
            with_state = _median_us(lambda: random_set.build_slice(start, size, size, state=state), args.piece,
                                    max(args.repeat, 21))  # a piece is quick: more repeats against the noise
            without = _median_us(lambda: _forget() or random_set.build_slice(start, size, size), args.piece,
                                 args.repeat)  # from the seed: no state, and no state this process passed
            way = "kernel" if kernel else "numpy"
            print(f"{size:>9} {way:>6} {build:7.2f} {walk:6.2f} {with_state:12.2f} {without:9.2f}")
        random_set.KERNEL = None
        if other is not None:
            assert _same(other.build(size).columns, problems.get_set("random", size=size).columns), "columns differ"
            old, new = [], []
            for _ in range(args.repeat):  # alternate, so that both see the same load of the machine
                old.append(_median_us(lambda: other.build(size), size, 1))
                new.append(_median_us(lambda: random_set.build(size), size, 1))
            o, n = statistics.median(old), statistics.median(new)
            print(f"{'':>9} build: {args.against} {o:.2f} us, this one {n:.2f} us per instance: {o / n:.1f}x "
                  f"(identical columns)")
            late = _median_us(lambda: other.build_slice(start, size, size), args.piece, 1)
            print(f"{'':>9} late piece of {args.piece}: {args.against} {late:.2f} us per instance")


if __name__ == "__main__":
    main()
