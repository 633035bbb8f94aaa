"""The harvest env's small vector helpers: what its observations and goals are built from,
in plain floats (the same doubles as the array arithmetic, for a fraction of its cost)."""

from __future__ import annotations

import numpy as np

from vgpa_cli.sim.state import WorldState


def floats(v) -> list[float]:
    return v.tolist() if isinstance(v, np.ndarray) else [float(x) for x in v]


def axis_order(rel: list[list[float]]) -> list[int]:
    """Indices of obstacle offsets from the target, nearest the target's axis (horizontally)
    first; ties keep their order. `np.hypot` over all of them at once computes each distance
    with the same per-element routine as a call per obstacle (checked bit for bit on a
    million pairs), for one NumPy call instead of one each."""
    if len(rel) < 2:
        return list(range(len(rel)))
    d = np.hypot([r[0] for r in rel], [r[1] for r in rel]).tolist()
    return sorted(range(len(rel)), key=d.__getitem__)


def minus(a: np.ndarray, b: np.ndarray) -> list[float]:
    """a − b of two 3-vectors as floats (the same doubles as the array subtraction)."""
    (ax, ay, az), (bx, by, bz) = a.tolist(), b.tolist()
    return [ax - bx, ay - by, az - bz]


def centres(s: WorldState) -> tuple[list[float], list[list[float]]]:
    """The true target's and obstacles' centres as lists: the ROI tests read them
    coordinate by coordinate, and a list's floats cost a fraction of an array's scalars."""
    return s.target.position.tolist(), [o.position.tolist() for o in s.obstacles]
