"""How many cores this process may use: one per core by default, `VGPA_WORKERS` if set.

Read by the trial workers (`evaluation.parallel`) and by the learners' updates, which run
while the workers are idle and take torch's threads for that time (`update_threads`)."""

from __future__ import annotations

import os
import functools
from collections.abc import Callable, Iterator
from contextlib import contextmanager
from typing import Any, TypeVar

F = TypeVar("F", bound=Callable[..., Any])

WORKERS_ENV = "VGPA_WORKERS"
"""Overrides the number of cores used (e.g. 1 on a machine shared with a training)."""


def cores() -> int:
    value = os.environ.get(WORKERS_ENV, "")
    if value.strip():
        return max(1, int(value))
    return max(1, os.cpu_count() or 1)


@contextmanager
def update_threads() -> Iterator[None]:
    """torch's intra-op threads raised to `cores()` for a block of gradient steps, then
    back: the two cores are the learner's while no trial runs. The updates come out the
    same with one thread or two here (256-unit layers, this build's BLAS: checked bit for bit
    by `tests/test_finetune.py`); a forked worker sets its own back to one."""
    import torch

    before, wanted = torch.get_num_threads(), cores()
    if wanted != before:
        torch.set_num_threads(wanted)
    try:
        yield
    finally:
        if wanted != before:
            torch.set_num_threads(before)


def updating(fn: F) -> F:
    """`fn` (a block of gradient steps) run inside `update_threads`."""
    @functools.wraps(fn)
    def wrapped(*args: Any, **kwargs: Any) -> Any:
        with update_threads():
            return fn(*args, **kwargs)
    return wrapped  # type: ignore[return-value]
