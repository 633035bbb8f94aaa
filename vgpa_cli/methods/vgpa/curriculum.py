"""Start-state curricula for the low level (docs/design.md §5; the pick-and-place trick of the HER
paper and Florensa et al.'s reverse curriculum).

A share of *training* episodes (`curriculum.share`) begin nearer where an option's
work is, and their first option is that option; `curriculum_push` of them (half by default)
are the push's, the rest the grasp's:

- grasp, `after-push`: a world recorded in an earlier training trial at the moment a push
  reached its sub-goal in the true world (the obstacle in Eq. 8's band, the target in place)
  — exactly where a grasp really begins after a good push. Kept in a pool of `capacity`
  snapshots (physics as `.bullet` bytes, the world's bookkeeping, the trial's own scenario),
  replaced at random when full. Half the grasp's starts when the pool has any;
- grasp, `pre-grasp`: the scene with the cup beneath the target, below every fruit in its
  column, at a depth and lateral offset that widen with the success w of the grasps begun
  there (close under the target at first; up to 50 mm further down and 18 mm aside at
  w = 1);
- push, `pre-push`: the reverse curriculum of the push. The cup starts beside the obstacle
  the push will handle (the ROI obstacle nearest the target's axis), on the target's side of
  it, its rim at the obstacle's centre height — where a push's contact begins — or, for an
  obstacle too far off the axis for a lateral push (a side fruit the rising wall deflects),
  beneath the target. As the pushes begun there succeed (w), the start slides back towards
  the scenario's own start (a uniform fraction up to w of the way), so the push learns its
  approach last;
- push, `mid-push` (with `curriculum_midpush` > 0; a share of the push's starts once any is
  recorded): a world recorded in an earlier training push at the furthest its obstacle got
  (≥ 10 mm off, short of Eq. 8's band, the target in place) — progress kept, so the next
  push goes on from there (go-explore's return to promising states): HER's relabelled goals
  otherwise only span the offsets random pushes reach, and the band lies beyond them.

The widening w of a kind is the smoothed success of that kind's own curriculum options
(`report`, an EMA over episodes), not the stage's greedy success from the scenario's start:
Florensa's rule — starts move away from the goal as the nearer ones are mastered. Driven by
the success from the scenario's start, a push that has not yet learnt its approach would
never see a start farther than where it began, and never learn it.

A start never places the cup in or on a fruit (it is lowered below any fruit in its column).
Only at an episode's start, never during a trial, and never in validation or evaluation,
which reset to the scenario's own start. Every draw comes from the loop's generator, and the
pool is part of the checkpoint, so a resumed run draws what the uninterrupted one would.
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass
from typing import Any

import numpy as np

from vgpa_cli.envs import rewards as R
from vgpa_cli.envs.harvest_env import StrawberryHarvestEnv, TrialSnapshot
from vgpa_cli.perception.roi import obstacles_in_roi
from vgpa_cli.scenarios.model import Scenario

CLEARANCE = 0.008
"""Gap kept between a starting cup and the fruit around it (m): more than the env's ±5 mm
start jitter."""
DEPTH = (0.005, 0.050)
"""Pre-grasp depth below the clearance: up to DEPTH[0] + S·DEPTH[1] (m)."""
LATERAL = (0.003, 0.015)
"""Pre-grasp lateral offset from the target's axis: within LATERAL[0] + S·LATERAL[1] (m)."""
LATERAL_PUSH = 0.024
"""An obstacle nearer the target's axis than this is pushed sideways from beside it; one
further out is deflected by the rising wall, so its push starts beneath the target (the
tuned scripted push's own split, `TUNED_PUSH_PLAN.push_within`)."""
KINDS = ("after-push", "pre-grasp", "pre-push", "mid-push")
WIDEN_BETA = 0.95
"""Smoothing of a kind's widening per curriculum episode (≈ its last 20 episodes)."""


@dataclass
class _Entry:
    snapshot: TrialSnapshot
    source: Scenario
    """The training scene the trial was drawn from (its id and level)."""


@dataclass
class Start:
    kind: str
    """One of `KINDS`."""
    option: int
    """The option the episode begins with."""
    scenario: Scenario
    """The scene the episode counts as (id, level)."""
    load: Scenario
    """What the trial's reset loads: the scene with a moved start, or the scene (an
    after-push snapshot then restores its recorded world into it)."""
    snapshot: TrialSnapshot | None = None


class StartCurriculum:
    def __init__(self, share: float, capacity: int = 200, push: float = 0.5,
                 midpush: float = 0.0) -> None:
        self.share = float(share)
        self.push = float(push)
        self.midpush = float(midpush)
        self.progress: list[_Entry] = []
        """`mid-push` starts: worlds where a push had got its obstacle furthest."""
        self.capacity = int(capacity)
        self.pool: list[_Entry] = []
        self.counts = {k: 0 for k in (*KINDS, "offered")}
        self.widen = {"pre-grasp": 0.0, "pre-push": 0.0}
        """w per kind: the EMA of its curriculum options' success (see the module doc)."""

    # ------------------------------------------------------------------ recording
    def offer(self, env: StrawberryHarvestEnv, source: Scenario,
              rng: np.random.Generator) -> None:
        """Record the world as it is now (a push just reached its sub-goal)."""
        if self.share > 0:
            self.offer_snapshot(env.snapshot(), source, rng)

    def offer_snapshot(self, snapshot: TrialSnapshot, source: Scenario,
                       rng: np.random.Generator) -> None:
        """Record a world taken where a push reached its sub-goal (`offer`, or an episode
        played elsewhere: `methods.vgpa.episode.apply_episode`)."""
        if self.share <= 0:
            return
        self.counts["offered"] += 1
        self._keep(self.pool, _Entry(snapshot, source), rng)

    def offer_progress(self, snapshot: TrialSnapshot, source: Scenario,
                       rng: np.random.Generator) -> None:
        """Record a world where a push had got its obstacle furthest (see `mid-push`)."""
        if self.share > 0 and self.midpush > 0:
            self._keep(self.progress, _Entry(snapshot, source), rng)

    def _keep(self, pool: list[_Entry], entry: _Entry, rng: np.random.Generator) -> None:
        if len(pool) < self.capacity:
            pool.append(entry)
        else:
            pool[int(rng.integers(len(pool)))] = entry

    def report(self, start: Start, achieved: bool) -> None:
        """The first option of an episode begun at `start` ended, reaching its sub-goal or
        not: the kind's widening follows."""
        if start.kind in self.widen:
            self.widen[start.kind] = WIDEN_BETA * self.widen[start.kind] + (
                1.0 - WIDEN_BETA) * float(achieved)

    # ------------------------------------------------------------------ drawing
    def draw(self, scene: Scenario, rng: np.random.Generator,
             env: StrawberryHarvestEnv) -> Start | None:
        """None (the scenario's own start) with probability 1 − share, else a start."""
        if self.share <= 0 or rng.random() >= self.share:
            return None
        if rng.random() < self.push:
            if self.progress and rng.random() < self.midpush:
                e = self.progress[int(rng.integers(len(self.progress)))]
                self.counts["mid-push"] += 1
                return Start("mid-push", R.PUSH, e.source, e.source, e.snapshot)
            self.counts["pre-push"] += 1
            return Start("pre-push", R.PUSH, scene,
                         pre_push_scene(scene, env, rng, self.widen["pre-push"]))
        if self.pool and rng.random() < 0.5:
            e = self.pool[int(rng.integers(len(self.pool)))]
            self.counts["after-push"] += 1
            return Start("after-push", R.GRASP, e.source, e.source, e.snapshot)
        self.counts["pre-grasp"] += 1
        return Start("pre-grasp", R.GRASP, scene,
                     pre_grasp_scene(scene, env, rng, self.widen["pre-grasp"]))

    # ------------------------------------------------------------------ checkpoint
    def state(self) -> dict[str, Any]:
        return {"pool": self.pool, "counts": dict(self.counts), "widen": dict(self.widen),
                "progress": self.progress}

    def load_state(self, state: dict[str, Any]) -> None:
        self.pool = list(state["pool"])
        self.progress = list(state.get("progress", []))
        self.counts = {**{k: 0 for k in (*KINDS, "offered")}, **state["counts"]}
        self.widen = dict(state["widen"])


def pre_grasp_scene(scene: Scenario, env: StrawberryHarvestEnv, rng: np.random.Generator,
                    s_grasp: float) -> Scenario:
    """`scene` with the cup starting beneath the target: laterally within
    LATERAL[0] + S·LATERAL[1] of its axis, the rim CLEARANCE + up to DEPTH[0] + S·DEPTH[1]
    below the target, lowered below any fruit in its column."""
    return _with_start(scene, env, _pre_grasp(scene, env, rng, s_grasp))


def pre_push_scene(scene: Scenario, env: StrawberryHarvestEnv, rng: np.random.Generator,
                   s_push: float) -> Scenario:
    """`scene` with the cup starting where the push of its nearest-axis ROI obstacle begins
    (see the module doc), slid back towards the scenario's own start by a uniform fraction
    up to S_push."""
    g = env.cfg.gripper
    t = np.asarray(scene.target.rest_position, dtype=float)
    rel = [np.asarray(o.rest_position, dtype=float) - t for o in scene.obstacles]
    inside = obstacles_in_roi(np.zeros(3), rel, env.cfg.task)
    if not inside or float(np.hypot(*rel[inside[0]][:2])) >= LATERAL_PUSH:
        begin = _pre_grasp(scene, env, rng, 0.0)
    else:
        i = inside[0]
        q, r_o = rel[i], scene.obstacles[i].radius
        d = _away(q, [o for j, o in enumerate(rel) if j != i])
        top_rim = -scene.target.radius - CLEARANCE
        begin = t + np.array([q[0] - d * (g.outer_radius + r_o + CLEARANCE), q[1],
                              min(q[2], top_rim) - g.ee_below_rim])
    u = rng.uniform(0.0, float(np.clip(s_push, 0.0, 1.0)))
    start = begin + u * (np.asarray(scene.gripper_start.position, dtype=float) - begin)
    return _with_start(scene, env, start)


def _away(q: np.ndarray, others: list[np.ndarray]) -> float:
    """Along x, away from the target's axis; an obstacle right under it goes to the side with
    fewer other fruit (the scripted push's rule)."""
    if abs(q[0]) > 0.004:
        return float(np.sign(q[0]))
    load = sum(np.sign(o[0]) for o in others if abs(o[0]) > 0.004)
    return -1.0 if load > 0 else 1.0


def _pre_grasp(scene: Scenario, env: StrawberryHarvestEnv, rng: np.random.Generator,
               s: float) -> np.ndarray:
    g = env.cfg.gripper
    s = float(np.clip(s, 0.0, 1.0))
    t = np.asarray(scene.target.rest_position, dtype=float)
    r = (LATERAL[0] + s * LATERAL[1]) * np.sqrt(rng.random())
    phi = rng.uniform(0.0, 2.0 * np.pi)
    z = t[2] - scene.target.radius - CLEARANCE - g.ee_below_rim - rng.uniform(
        0.0, DEPTH[0] + s * DEPTH[1])
    return np.array([t[0] + r * np.cos(phi), t[1] + r * np.sin(phi), z])


def _with_start(scene: Scenario, env: StrawberryHarvestEnv, ee: np.ndarray) -> Scenario:
    """`scene` with the cup starting at `ee`, lowered below any fruit whose sphere reaches
    into the cup's volume (so no fruit starts inside or on the cup)."""
    g = env.cfg.gripper
    x, y, z = (float(v) for v in ee)
    below = g.height - g.ee_below_rim
    for _ in range(len(scene.fruits) + 1):  # lowering under one fruit may meet another
        moved = False
        for f in scene.fruits:
            c = np.asarray(f.rest_position, dtype=float)
            reach = np.hypot(c[0] - x, c[1] - y) < g.outer_radius + f.radius
            overlaps = c[2] - f.radius < z + g.ee_below_rim + CLEARANCE and \
                c[2] + f.radius > z - below - CLEARANCE
            if reach and overlaps:
                z = c[2] - f.radius - CLEARANCE - g.ee_below_rim
                moved = True
        if not moved:
            break
    start = dataclasses.replace(scene.gripper_start, position=(x, y, z))
    return dataclasses.replace(scene, gripper_start=start)
