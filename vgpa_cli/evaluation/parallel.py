"""Trials in worker processes, one per core by default, with the same outcomes for any number.

A trial is a function of its scene and its trial index alone (`protocol.trial_seed`; a
training rollout draws its own generator from its (seed, iteration, trial) key), so where it
runs cannot change it. `trial_map` runs a function over a list of trials in `workers`
forked processes and yields the results in the list's order: the caller writes them to the
database (the workers never touch it) as they come, so a killed run keeps what was written.

Forked, the workers inherit the parent's env, controller and networks as they are — copies:
nothing is pickled but the trial keys and the results, and nothing a worker does reaches the
parent but its results. Each worker keeps torch to one thread (a forked child of a process
whose OpenMP pool is up would hang in its first parallel region; and the two cores are the
workers'). `workers = 1`, or a single trial, runs in this process.
"""

from __future__ import annotations

import multiprocessing as mp
from collections.abc import Callable, Iterable, Iterator, Sequence
from concurrent.futures import ProcessPoolExecutor
from typing import Any, TypeVar

from vgpa_cli.machine import WORKERS_ENV, cores  # noqa: F401 - WORKERS_ENV: the knob's name

T = TypeVar("T")
R = TypeVar("R")

_TASK: Callable[[Any], Any] | None = None
"""The function the forked workers run (set before the fork, inherited by them)."""


def default_workers() -> int:
    """One per core (`VGPA_WORKERS` if set: `machine.cores`)."""
    return cores()


def resolve_workers(workers: int | None) -> int:
    return default_workers() if workers is None or workers <= 0 else int(workers)


def _start_worker() -> None:
    import torch

    torch.set_num_threads(1)
    global _IN_WORKER
    _IN_WORKER = True


_IN_WORKER = False


def _run(item: Any) -> Any:
    assert _TASK is not None
    return _TASK(item)


def trial_map(fn: Callable[[T], R], items: Sequence[T] | Iterable[T],
              workers: int | None = None) -> Iterator[R]:
    """`fn` over `items`, in `workers` forked processes (None or 0: `default_workers()`),
    yielding results in order. Inside a worker it runs in that worker (no pool of pools)."""
    global _TASK
    items = list(items)
    n = resolve_workers(workers)
    if n <= 1 or len(items) <= 1 or _IN_WORKER:
        yield from map(fn, items)
        return
    previous, _TASK = _TASK, fn
    try:
        with ProcessPoolExecutor(min(n, len(items)), mp_context=mp.get_context("fork"),
                                 initializer=_start_worker) as pool:
            yield from pool.map(_run, items, chunksize=1)
    finally:
        _TASK = previous
