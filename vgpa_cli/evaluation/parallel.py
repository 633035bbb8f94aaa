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


def in_worker() -> bool:
    """Whether this process is a trial worker or a twin (which start none of their own)."""
    return _IN_WORKER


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


# ---------------------------------------------------------------------------- a twin
class TwinError(RuntimeError):
    """A job failed in the twin (its traceback as the message)."""


def _twin_main(conn, context) -> None:
    import signal
    import traceback

    import torch

    signal.signal(signal.SIGINT, signal.SIG_IGN)  # Ctrl-C is the parent's to handle
    # a kill ends the twin quietly: the parent's handler (the runner's, which marks the run
    # KILLED and raises) was inherited by the fork and is not the twin's to run
    signal.signal(signal.SIGTERM, signal.SIG_DFL)
    torch.set_num_threads(1)
    global _IN_WORKER
    _IN_WORKER = True
    while True:
        try:
            fn, args = conn.recv()
        except (EOFError, OSError):  # the parent is gone
            return
        try:
            conn.send(("ok", fn(context, *args)))
        except BaseException:  # noqa: BLE001 - the parent raises it
            conn.send(("error", traceback.format_exc()))


class Twin:
    """A forked copy of this process that lives as long as a loop and runs jobs beside it.

    `trial_map` forks a pool for every batch of trials; a training that plays two episodes,
    or two trials, at a time thousands of times over would pay a fork of its whole memory
    each time. The twin is forked once, with `context` (the loop's agent, its env): each
    job is `fn(context, *args)` run in the twin's copy (`fn` a module-level function, the
    args pickled), and what it returns comes back. Whatever the twin must know of the
    parent's progress since the fork (new weights) travels in the args. `Twin.run` shares
    a job list between the twin and this process and returns the results in order, so it
    comes out the same whether it ran on one core or two."""

    def __init__(self, context: Any) -> None:
        ctx = mp.get_context("fork")
        self.conn, child = ctx.Pipe()
        self.process = ctx.Process(target=_twin_main, args=(child, context), daemon=True)
        self.process.start()
        child.close()
        self.context = context

    def submit(self, fn: Callable[..., Any], *args: Any) -> None:
        self.conn.send((fn, args))

    def result(self) -> Any:
        kind, value = self.conn.recv()
        if kind == "error":
            raise TwinError(value)
        return value

    def run(self, fn: Callable[..., Any], jobs: Sequence[tuple]) -> list[Any]:
        """`fn(context, *job)` for every job, the results in the jobs' order: each of the
        two processes takes the next job whenever it is free (trials differ in length by
        ten times), so where a job ran depends on timing but what it returns does not."""
        out: list[Any] = [None] * len(jobs)
        todo = list(range(len(jobs)))
        remote: int | None = None
        while todo or remote is not None:
            if remote is None and todo:
                remote = todo.pop()  # the twin works from the end of the list
                self.submit(fn, *jobs[remote])
            if remote is not None and (not todo or self.conn.poll()):
                out[remote] = self.result()
                remote = None
                continue
            i = todo.pop(0)
            out[i] = fn(self.context, *jobs[i])
        return out

    def close(self) -> None:
        try:
            self.conn.close()
        finally:
            self.process.join(timeout=5)
            if self.process.is_alive():
                self.process.terminate()


def twin_map(twin: Twin | None, context: Any, fn: Callable[..., Any],
             jobs: Sequence[tuple]) -> list[Any]:
    """`Twin.run`, or with no twin every job here, in order."""
    if twin is None:
        return [fn(context, *job) for job in jobs]
    return twin.run(fn, jobs)
