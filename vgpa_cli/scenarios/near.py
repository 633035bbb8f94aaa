"""Near duplicates: whether a scene is, to a learner, another scene.

A content hash (`suites.scene_hash`) tells a copied scene; a scene moved by a micrometre has
another hash but is the same scene to a learner, and so is a held-out cluster moved as a
whole by a few millimetres or given one more fruit far away. `near_duplicates` says, per
scene, which scene of another set it is near: after the best rigid translation, its target,
its gripper's start and each of the other scene's obstacles within `NEAR_M` (1 mm) in every
position and size and `NEAR_DEG` (1°) in every angle, obstacles matched as a set, whatever
extra obstacles it adds. The held-out guard (`vgpa_cli.suites`) refuses a scene near a
held-out one. Imports only the scenario model.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

from vgpa_cli.scenarios.model import FruitSpec, Scenario

NEAR_M = 0.001
"""A scene is near a held-out one (`near_duplicates`) if, after the best rigid translation,
every position and size differs by at most this (m): each coordinate of each attach point
and of the gripper's start, each peduncle length, each diameter."""
NEAR_DEG = 1.0
"""… and every angle (the gripper start's roll and pitch) by at most this (degrees)."""
_SLACK = 1e-9
"""Float slack on the tolerances: files round to 1 µm, so 1.000 mm apart is within."""
NEAR = f"within {NEAR_M * 1000:g} mm / {NEAR_DEG:g}°"
"""How messages say `near_duplicates`."""


@dataclass(frozen=True)
class Shapes:
    """Scenes as arrays, for the near-duplicate rule (`near_duplicates`)."""

    ids: tuple[str, ...]
    head: np.ndarray
    """(N, 8), m: the target's attach x, y, z, peduncle length and diameter; the gripper
    start's x, y, z."""
    angles: np.ndarray
    """(N, 2), rad: the gripper start's roll and pitch."""
    obstacles: tuple[np.ndarray, ...]
    """Per scene (n, 5), m: each obstacle's attach x, y, z, peduncle length, diameter."""

    @classmethod
    def of(cls, scenarios: Sequence[Scenario]) -> Shapes:
        return cls(
            ids=tuple(s.id for s in scenarios),
            head=np.array([[*_fruit(s.target), *s.gripper_start.position] for s in scenarios],
                          dtype=float).reshape(-1, 8),
            angles=np.array([[s.gripper_start.roll, s.gripper_start.pitch] for s in scenarios],
                            dtype=float).reshape(-1, 2),
            obstacles=tuple(np.array([_fruit(o) for o in s.obstacles],
                                     dtype=float).reshape(-1, 5) for s in scenarios),
        )

    @classmethod
    def joined(cls, parts: Sequence[Shapes]) -> Shapes:
        """Several sets of scenes as one, in order."""
        return cls(ids=tuple(i for p in parts for i in p.ids),
                   head=np.concatenate([p.head for p in parts]),
                   angles=np.concatenate([p.angles for p in parts]),
                   obstacles=tuple(o for p in parts for o in p.obstacles))

    @property
    def n_obstacles(self) -> np.ndarray:
        return np.array([len(o) for o in self.obstacles], dtype=int)


def _fruit(f: FruitSpec) -> tuple[float, ...]:
    """The numbers of a fruit that the near-duplicate rule compares: where it hangs and how
    big it is. Its mass and colour are left out: the same geometry with a heavier or paler
    fruit is still the held-out scene to a learner."""
    return (*f.attach, f.peduncle_length, f.diameter)


def near_duplicates(scenarios: Sequence[Scenario], of: Sequence[Scenario] | Shapes
                    ) -> list[str | None]:
    """Per scenario, the id of a scene of `of` it is near, or None.

    Near: after the best rigid translation of the whole scene, its target, its gripper's
    start and each of the held-out scene's obstacles match within `NEAR_M` and `NEAR_DEG`,
    whatever extra obstacles it adds. Quantity by quantity (the max-norm): each coordinate of
    an attach point and of the gripper's start within `NEAR_M` once translated; each peduncle
    length and diameter within `NEAR_M` (a translation does not change them); the start's
    roll and pitch within `NEAR_DEG` (wrapped). The held-out obstacles are matched one to
    one to obstacles of the scene, in any order, all under the same translation; the
    scene's other obstacles do not count: a held-out cluster with a fruit added far away, or
    moved as a whole by a few millimetres, is still the held-out cluster to a learner.
    Masses, colours and mounts do not count (`_fruit`)."""
    held = of if isinstance(of, Shapes) else Shapes.of(list(of))
    out: list[str | None] = [None] * len(scenarios)
    if not scenarios or not held.ids:
        return out
    cand = Shapes.of(list(scenarios))
    tol, rad = NEAR_M + _SLACK, math.radians(NEAR_DEG) + _SLACK
    d_ang = cand.angles[:, None, :] - held.angles[None, :, :]
    d_ang = np.abs((d_ang + math.pi) % (2 * math.pi) - math.pi)
    # the translations that carry the target (attach, cols 0-2) and the gripper's start
    # (cols 5-7) onto the held-out scene's: one box each; near only where they overlap
    shift_target = held.head[None, :, 0:3] - cand.head[:, None, 0:3]
    shift_start = held.head[None, :, 5:8] - cand.head[:, None, 5:8]
    lo = np.maximum(shift_target, shift_start) - tol
    hi = np.minimum(shift_target, shift_start) + tol
    close = ((lo <= hi).all(axis=2)
             & (np.abs(cand.head[:, None, 3:5] - held.head[None, :, 3:5]).max(axis=2) <= tol)
             & (d_ang.max(axis=2) <= rad)
             & (cand.n_obstacles[:, None] >= held.n_obstacles[None, :]))
    for i, h in zip(*np.nonzero(close)):  # few pairs get this far
        if out[i] is None and _matched(cand.obstacles[i], held.obstacles[h], lo[i, h],
                                       hi[i, h], tol):
            out[i] = held.ids[h]
    return out


def _matched(scene: np.ndarray, held: np.ndarray, lo: np.ndarray, hi: np.ndarray,
             tol: float) -> bool:
    """Whether every held-out obstacle (rows of `held`) pairs with its own obstacle of
    `scene`, all under one translation in the box [`lo`, `hi`] (what the target and the
    start already allow), each pair within `tol` (a depth-first search over the pairings,
    the box narrowing with each pair; the rows of `scene` left over are extra obstacles)."""
    same_size = np.abs(scene[None, :, 3:5] - held[:, None, 3:5]).max(axis=2) <= tol
    shift = held[:, None, 0:3] - scene[None, :, 0:3]  # (held, scene, 3)
    used = [False] * len(scene)

    def pair(j: int, lo: np.ndarray, hi: np.ndarray) -> bool:
        if j == len(held):
            return True
        for i in np.nonzero(same_size[j])[0]:
            if used[i]:
                continue
            lo_i, hi_i = np.maximum(lo, shift[j, i] - tol), np.minimum(hi, shift[j, i] + tol)
            if (lo_i <= hi_i).all():
                used[i] = True
                if pair(j + 1, lo_i, hi_i):
                    return True
                used[i] = False
        return False

    return pair(0, lo, hi)
