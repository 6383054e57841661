"""The one timing helper of the benchmarks: every timed figure, ours and a peer's alike.

The rules it applies to every callable it times, so that a row is fair by construction:

- ``warmup`` untimed calls first (compile, caches, first-call costs paid), then ``repeat``
  timed calls, the same counts for every callable of a comparison;
- each call's result is passed to ``block`` inside the timed region: :func:`block` waits
  for JAX arrays (``jax.block_until_ready``) and returns anything else (NumPy, scipy
  objects) as is, so an asynchronous JAX result is not timed as done before it is and a
  NumPy one pays nothing extra;
- :func:`compare` interleaves the callables round by round (the order reversed every
  other round), so a slow spell of this shared machine hits all of them, not one;
- each call's process CPU time is recorded beside its wall time: ``cores_busy`` (CPU
  seconds per wall second, median over the calls) says how many cores the call kept busy
  (about 1 for NumPy's single-threaded loops, up to the CPU count for XLA's thread pool).

The benchmarks run as scripts (``python benchmarks/bench_speed.py``), so their own folder
is first on ``sys.path`` and they import this module as ``timer``. It imports JAX only if
the caller has: :func:`block` looks JAX up in ``sys.modules`` (a result cannot be a JAX
array otherwise), so a process that pins its CPUs before JAX starts may import it first.
"""

from __future__ import annotations

import os
import sys
import time
from collections.abc import Callable
from dataclasses import dataclass

import numpy as np


def block(x):
    """``x`` once it is computed: ``jax.block_until_ready`` where it holds JAX arrays (any
    pytree of them), ``x`` itself otherwise (NumPy arrays, scipy objects: nothing to wait for)."""
    jax = sys.modules.get("jax")
    if jax is None:
        return x
    if any(isinstance(leaf, jax.Array) for leaf in jax.tree_util.tree_leaves(x)):
        return jax.block_until_ready(x)
    return x


def cpu_count() -> int:
    """CPUs this process may run on (its affinity mask where the platform has one)."""
    return len(os.sched_getaffinity(0)) if hasattr(os, "sched_getaffinity") else os.cpu_count() or 1


@dataclass(frozen=True)
class Timing:
    """Wall and process CPU seconds of each timed call (warm-up calls excluded)."""

    wall: tuple[float, ...]
    cpu: tuple[float, ...]
    warmup: int

    @property
    def repeat(self) -> int:
        return len(self.wall)

    @property
    def median(self) -> float:
        return float(np.median(self.wall))

    @property
    def min(self) -> float:
        return float(np.min(self.wall))

    @property
    def max(self) -> float:
        return float(np.max(self.wall))

    @property
    def cores_busy(self) -> float:
        """CPU seconds per wall second of a call (median over the calls)."""
        return float(np.median([c / w if w > 0 else 0.0 for c, w in zip(self.cpu, self.wall)]))

    def as_dict(self) -> dict:
        return {"median_s": self.median, "min_s": self.min, "max_s": self.max, "repeat": self.repeat,
                "warmup": self.warmup, "cores_busy": self.cores_busy}


def _timed_call(fn: Callable, args: tuple, block: Callable):
    c0, t0 = time.process_time(), time.perf_counter()
    out = block(fn(*args))
    return out, time.perf_counter() - t0, time.process_time() - c0


def call_timed(fn: Callable, *args, block: Callable = block):
    """(result, seconds) of one call, the result blocked on: a first call (compile
    included) where the caller wants that, not a warm figure."""
    out, wall, _ = _timed_call(fn, args, block)
    return out, wall


def time_calls(fn: Callable, *args, repeat: int = 7, warmup: int = 1, block: Callable = block) -> Timing:
    """``warmup`` untimed calls of ``fn(*args)``, then ``repeat`` timed ones, back to back."""
    for _ in range(warmup):
        block(fn(*args))
    wall, cpu = [], []
    for _ in range(repeat):
        _, w, c = _timed_call(fn, args, block)
        wall.append(w)
        cpu.append(c)
    return Timing(tuple(wall), tuple(cpu), warmup)


def median_time(fn: Callable, *args, repeat: int = 7, warmup: int = 1, block: Callable = block) -> float:
    """Median wall seconds of :func:`time_calls`."""
    return time_calls(fn, *args, repeat=repeat, warmup=warmup, block=block).median


def compare(fns: dict[str, Callable], rounds: int = 5, repeat: int = 3, warmup: int = 1,
            block: Callable = block) -> dict[str, Timing]:
    """The zero-argument callables ``fns`` timed side by side: each warmed up ``warmup``
    times, then ``rounds`` rounds in which each is called ``repeat`` times in turn (the
    order reversed every other round), every call's result passed to ``block``. Every
    callable gets the same number of calls, ``warmup + rounds * repeat``."""
    for fn in fns.values():
        for _ in range(warmup):
            block(fn())
    wall: dict[str, list[float]] = {k: [] for k in fns}
    cpu: dict[str, list[float]] = {k: [] for k in fns}
    keys = list(fns)
    for r in range(rounds):
        for k in keys if r % 2 == 0 else keys[::-1]:
            for _ in range(repeat):
                _, w, c = _timed_call(fns[k], (), block)
                wall[k].append(w)
                cpu[k].append(c)
    return {k: Timing(tuple(wall[k]), tuple(cpu[k]), warmup) for k in fns}


def side_by_side(fns: dict[str, Callable], rounds: int = 5, repeat: int = 3, warmup: int = 1,
                 block: Callable = block) -> dict[str, float]:
    """Median wall seconds of each callable of :func:`compare`."""
    return {k: t.median for k, t in compare(fns, rounds, repeat, warmup, block).items()}
