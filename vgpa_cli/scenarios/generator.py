"""The scenario generator: clusters at the paper's three occlusion levels (Sec. IV-B).

- slight: one obstacle, at one side of the target at mid height, or in the lower-middle
  region beneath it;
- moderate: an obstacle beneath the target plus one at a side;
- dense: one or two obstacles beneath and lateral obstacles on both sides (3–5 in all).

Fruit hang straight below their attach points under the gutter, so a placement is a rest
position of the fruit centre and the attach point is straight above it. Every random number
comes from one `numpy.random.Generator` seeded from the suite seed: the same seed writes the
same bytes. Fruit never start touching (centres ≥ r_i + r_j + `min_gap` apart).
"""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Callable, Sequence
from dataclasses import dataclass

import numpy as np

from vgpa_cli.config import GutterConfig
from vgpa_cli.scenarios.model import LEVELS, FruitSpec, GripperStart, Level, Scenario

RIPE = (0.82, 0.08, 0.10)


@dataclass(frozen=True)
class GeneratorConfig:
    target_diameter: tuple[float, float] = (0.028, 0.034)
    """Ripe fruit diameter range (m)."""
    target_mass: tuple[float, float] = (0.012, 0.025)
    """Ripe fruit mass range (kg)."""
    target_peduncle: tuple[float, float] = (0.060, 0.085)
    """Target peduncle length (m): short enough to leave room for fruit hanging beneath."""
    obstacle_diameter: tuple[float, float] = (0.018, 0.026)
    """Unripe fruit diameter range (m)."""
    obstacle_mass: tuple[float, float] = (0.004, 0.010)
    """Unripe fruit mass range (kg)."""
    peduncle_limits: tuple[float, float] = (0.060, 0.120)
    """Every peduncle's length lies in this range (m)."""
    target_spread: tuple[float, float] = (0.03, 0.01)
    """Target attach point: uniform within ± these in x and y (m)."""
    beneath_offset: tuple[float, float] = (0.011, 0.040)
    """Lateral offset of a beneath obstacle from the target's axis (m): the lower-middle region
    reaches past the cavity's 24 mm radius to the ROI's edge, where a rising cup wall deflects
    the fruit (direct picking swallows a beneath fruit closer than ~22 mm, passes one beyond
    ~25 mm). Calibrated so that direct picking meets the paper's per-level rates
    (docs/decisions/world.md). Within a level of a suite the first beneath obstacle's offset is
    stratified over this range (`generate_suite`), so 20 scenes span it evenly."""
    beneath_gap: tuple[float, float] = (0.002, 0.012)
    """Clearance between a beneath obstacle and the target (m)."""
    side_gap: tuple[float, float] = (0.001, 0.008)
    """Clearance between a side obstacle and the target (m)."""
    side_height: tuple[float, float] = (-0.012, 0.006)
    """Height of a side obstacle's centre relative to the target's (m): about mid height."""
    side_depth: float = 0.008
    """Side obstacles sit within ± this of the target in y (m)."""
    dense_single_beneath: float = 0.6
    """Probability that a dense cluster has one obstacle beneath the target (else two)."""
    slight_side_prob: float = 0.35
    """Probability that a slight cluster's one obstacle hangs at a side (else beneath)."""
    min_gap: float = 0.001
    """No two fruit start closer than this surface to surface (m)."""
    start_below: tuple[float, float] = (0.040, 0.070)
    """The end-effector starts this far below the lowest fruit's bottom (m)."""
    start_spread: float = 0.020
    """The end-effector starts within ± this of the target's axis in x and y (m)."""
    train_count: int = 100
    val_count: int = 150
    """The validation split every choice is made on (50 per level)."""
    val_first: int = 30
    """val was first written with 30 scenes (10 per level); it grew to `val_count` by drawing
    the rest after them from the same stream, as a second block (`blocks`). So those 30
    stay byte for byte the scenes already measured, each level's first 10, and a run's
    per-epoch validation (the first scenes of each level) is what it was."""
    test_count: int = 60

    def blocks(self) -> dict[str, tuple[int, ...]]:
        """Scenes per split, in the blocks drawn one after another from the split's stream
        (`generate_suite`), the splits in the order they are generated."""
        first = min(self.val_first, self.val_count)
        val = tuple(n for n in (first, self.val_count - first) if n > 0)
        return {"train": (self.train_count,), "val": val, "test": (self.test_count,)}

    def counts(self) -> dict[str, int]:
        """Scenes per split, in the order they are generated."""
        return {name: sum(b) for name, b in self.blocks().items()}


def _u(rng: np.random.Generator, lo_hi: tuple[float, float]) -> float:
    return float(rng.uniform(lo_hi[0], lo_hi[1]))


def _unripe_color(rng: np.random.Generator) -> tuple[float, float, float]:
    if rng.random() < 0.7:  # green
        return (_u(rng, (0.35, 0.55)), _u(rng, (0.70, 0.85)), _u(rng, (0.25, 0.40)))
    return (_u(rng, (0.85, 0.93)), _u(rng, (0.88, 0.95)), _u(rng, (0.70, 0.80)))  # white


class _Cluster:
    """Places fruit one by one, rejecting overlaps and peduncles out of range."""

    def __init__(self, rng: np.random.Generator, cfg: GeneratorConfig, gutter_z: float,
                 rho_quantile: float | None = None):
        self.rng, self.cfg, self.gutter_z = rng, cfg, gutter_z
        self.rho_quantile = rho_quantile
        """Where in `beneath_offset` the first beneath obstacle hangs (None: at random)."""
        self.centres: list[np.ndarray] = []
        self.radii: list[float] = []

    def fits(self, centre: np.ndarray, radius: float) -> bool:
        length = self.gutter_z - centre[2]
        lo, hi = self.cfg.peduncle_limits
        if not lo <= length <= hi:
            return False
        return all(np.linalg.norm(centre - c) >= radius + r + self.cfg.min_gap
                   for c, r in zip(self.centres, self.radii))

    def add(self, centre: np.ndarray, diameter: float, mass: float, color, placement: str):
        self.centres.append(centre)
        self.radii.append(diameter / 2.0)
        return FruitSpec(
            attach=(float(centre[0]), float(centre[1]), self.gutter_z),
            peduncle_length=float(self.gutter_z - centre[2]),
            diameter=diameter, mass=mass, color=color, placement=placement,
        )


def _obstacle(cl: _Cluster, placement: str, side_sign: float = 1.0) -> FruitSpec | None:
    """One unripe fruit placed relative to the target (centre 0); None if it will not fit."""
    rng, cfg = cl.rng, cl.cfg
    t, rt = cl.centres[0], cl.radii[0]
    for _ in range(200):
        d = _u(rng, cfg.obstacle_diameter)
        r = d / 2.0
        if placement == "beneath":
            lo, hi = cfg.beneath_offset
            rho = _u(rng, cfg.beneath_offset) if cl.rho_quantile is None else (
                lo + cl.rho_quantile * (hi - lo))
            phi = float(rng.uniform(0.0, 2.0 * math.pi))
            dist = rt + r + _u(rng, cfg.beneath_gap)
            dz = -math.sqrt(max(dist * dist - rho * rho, 0.0))
            c = t + np.array([rho * math.cos(phi), rho * math.sin(phi), dz])
        elif placement == "side":
            dz = _u(rng, cfg.side_height)
            dy = float(rng.uniform(-cfg.side_depth, cfg.side_depth))
            dist = rt + r + _u(rng, cfg.side_gap)
            dx = math.sqrt(max(dist * dist - dz * dz - dy * dy, 0.0))
            c = t + np.array([side_sign * dx, dy, dz])
        else:  # behind: away from the camera, low, partly hidden
            dist = rt + r + _u(rng, cfg.side_gap)
            dz = _u(rng, (-0.025, 0.0))
            dx = float(rng.uniform(-0.015, 0.015))
            dy = math.sqrt(max(dist * dist - dz * dz - dx * dx, 0.0))
            c = t + np.array([dx, dy, dz])
        if cl.fits(c, r):
            if placement == "beneath":
                cl.rho_quantile = None  # stratified: the first beneath obstacle only
            return cl.add(c, d, _u(rng, cfg.obstacle_mass), _unripe_color(rng), placement)
    return None


def _placements(level: Level, rng: np.random.Generator, cfg: GeneratorConfig,
                variant: bool | None = None) -> list[tuple[str, float]]:
    """The obstacles of a `level` cluster. `variant` picks slight's side obstacle (else one
    beneath) or dense's single beneath obstacle (else two); None draws it with the level's
    probability."""
    s = 1.0 if rng.random() < 0.5 else -1.0
    if level == "slight":
        side = rng.random() < cfg.slight_side_prob if variant is None else variant
        return [("side", s)] if side else [("beneath", 0.0)]
    if level == "moderate":
        return [("beneath", 0.0), ("side", s)]
    single = rng.random() < cfg.dense_single_beneath if variant is None else variant
    n_beneath = 1 if single else 2
    out = [("beneath", 0.0)] * n_beneath + [("side", 1.0), ("side", -1.0)]
    if len(out) < 5 and rng.random() < 0.4:
        out.append(("behind", 0.0))
    return out


def generate_scenario(rng: np.random.Generator, level: Level, scenario_id: str, suite: str,
                      cfg: GeneratorConfig | None = None,
                      gutter: GutterConfig | None = None,
                      rho_quantile: float | None = None,
                      variant: bool | None = None) -> Scenario:
    """One scenario of `level`, every number drawn from `rng` (the first beneath obstacle's
    lateral offset at `rho_quantile` of its range, and the level's variant, if given: see
    `_placements`)."""
    cfg = cfg or GeneratorConfig()
    gz = (gutter or GutterConfig()).underside_z
    for _ in range(100):
        cl = _Cluster(rng, cfg, gz, rho_quantile)
        length = _u(rng, cfg.target_peduncle)
        x0 = float(rng.uniform(-cfg.target_spread[0], cfg.target_spread[0]))
        y0 = float(rng.uniform(-cfg.target_spread[1], cfg.target_spread[1]))
        target = cl.add(np.array([x0, y0, gz - length]), _u(rng, cfg.target_diameter),
                        _u(rng, cfg.target_mass), RIPE, "target")
        obstacles = [_obstacle(cl, kind, sign)
                     for kind, sign in _placements(level, rng, cfg, variant)]
        if all(o is not None for o in obstacles):
            break
    else:  # pragma: no cover - the ranges above always leave room
        raise RuntimeError(f"could not place a {level} cluster")
    lowest = min(c[2] - r for c, r in zip(cl.centres, cl.radii))
    start = (
        x0 + float(rng.uniform(-cfg.start_spread, cfg.start_spread)),
        y0 + float(rng.uniform(-cfg.start_spread, cfg.start_spread)),
        lowest - _u(rng, cfg.start_below),
    )
    return Scenario(
        id=scenario_id, level=level, target=target,
        obstacles=tuple(o for o in obstacles if o is not None),
        gripper_start=GripperStart(position=start), seed=int(rng.integers(0, 2**31 - 1)),
        suite=suite,
    )


def level_counts(total: int) -> dict[Level, int]:
    """Split `total` over the three levels as evenly as possible (slight gets the remainder)."""
    base, extra = divmod(total, len(LEVELS))
    return {lvl: base + (1 if i < extra else 0) for i, lvl in enumerate(LEVELS)}


Certifier = Callable[[Scenario], dict]
"""Returns a scenario's certificate: `{"trials": [{"trial", "solved", "plan", "rollouts"}, …]}`
(the oracle's, `vgpa_cli.evaluation.certify`); the generator keeps a draw only if every trial
start is solved. Passed in, so the generator knows nothing of agents."""

MAX_DRAWS = 50
"""A scene slot whose draws the oracle rejects this many times in a row is an error: the
level's parameters leave it unsolvable."""


def certified(certificate: dict) -> bool:
    """Every trial start of the certificate solved."""
    trials = certificate.get("trials", [])
    return bool(trials) and all(t.get("solved") for t in trials)


def draw_certified(draw: Callable[[], Sequence[Scenario]], certify: Certifier | None,
                   tallies: Sequence[dict[str, int]], slot: str) -> list[Scenario]:
    """The scenes of one slot: `draw()` (fresh numbers each call; a group of scenes that
    share them, such as the ladder's paired rungs) until the oracle certifies every scene of
    the group, each then carrying its certificate. `tallies[i]` counts the group's draws
    (`drawn`) and those in which scene i was not solved (`rejected`); a group of more than
    one also counts the draws thrown away for any of its scenes (`redrawn`)."""
    for _ in range(MAX_DRAWS):
        group = list(draw())
        for t in tallies:
            t["drawn"] += 1
        if certify is None:
            return group
        certs = [certify(s) for s in group]
        solved = [certified(c) for c in certs]
        for t, ok in zip(tallies, solved):
            t["rejected"] += not ok
        if all(solved):
            return [dataclasses.replace(s, certificate=c) for s, c in zip(group, certs)]
        if len(group) > 1:
            for t in tallies:
                t["redrawn"] = t.get("redrawn", 0) + 1
    raise RuntimeError(f"{slot}: {MAX_DRAWS} draws in a row rejected by the oracle")


def generate_suite(seed: int, suite: str, count: int | Sequence[int],
                   cfg: GeneratorConfig | None = None,
                   certify: Certifier | None = None,
                   manifest: dict[str, dict[str, int]] | None = None,
                   on_scene: Callable[[Scenario], None] | None = None) -> list[Scenario]:
    """`count` scenarios named `<suite>-<level>-<k>`, levels split evenly; `count` may be
    blocks (`GeneratorConfig.blocks`) drawn one after another from the suite's one stream,
    each split evenly over the levels, the slots numbered on from the block before: a suite
    grown by a block keeps its first scenes byte for byte.

    Within a level of a block the draws are stratified, so a 20-scene level has the
    composition its parameters say rather than a lucky one: the first beneath obstacle's
    offset gets scene slot k of n its own 1/n of the range (in a random order), and the
    level's variant (slight: side or beneath; dense: one beneath or two) holds in exactly
    round(p·n) slots. With `certify`, a draw the oracle cannot solve at every trial start is
    redrawn (same slot, fresh numbers) and `manifest[level]` counts `drawn` and `rejected`
    (over all blocks); the kept scenario carries its certificate."""
    cfg = cfg or GeneratorConfig()
    stream = {"train": 0, "test": 1, "val": 2}.get(suite, 3)
    rng = np.random.default_rng(np.random.SeedSequence([seed, stream]))
    out: list[Scenario] = []
    slots = dict.fromkeys(LEVELS, 0)  # scenes of each level drawn in the blocks before
    tally = {lvl: {"drawn": 0, "rejected": 0} for lvl in LEVELS}
    for block in ((count,) if isinstance(count, int) else count):
        out += _block(rng, suite, block, cfg, certify, slots, tally, on_scene)
    if manifest is not None:
        manifest.update({lvl: tally[lvl] for lvl in LEVELS if slots[lvl]})
    return out


def _block(rng: np.random.Generator, suite: str, count: int, cfg: GeneratorConfig,
           certify: Certifier | None, slots: dict[str, int],
           tally: dict[str, dict[str, int]],
           on_scene: Callable[[Scenario], None] | None) -> list[Scenario]:
    """One block of `generate_suite`: `count` scenes, stratified within each level, numbered
    on from `slots` (advanced), their draws and rejections added to `tally`."""
    out: list[Scenario] = []
    for level, n in level_counts(count).items():
        strata = rng.permutation(n)
        p = {"slight": cfg.slight_side_prob, "dense": cfg.dense_single_beneath}.get(level, 0.0)
        variants = rng.permutation(np.arange(n) < round(p * n))
        counts = tally[level]
        for k in range(n):
            u = (float(strata[k]) + float(rng.random())) / n
            sid = f"{suite}-{level}-{slots[level] + k:03d}"
            s, = draw_certified(
                lambda: [generate_scenario(rng, level, sid, suite, cfg, rho_quantile=u,
                                           variant=bool(variants[k]))],
                certify, [counts], sid)
            out.append(s)
            if on_scene is not None:
                on_scene(s)
        slots[level] += n
    return out


def generate_suites(seed: int, cfg: GeneratorConfig | None = None,
                    certify: Certifier | None = None,
                    manifest: dict | None = None,
                    on_scene: Callable[[Scenario], None] | None = None,
                    ) -> dict[str, list[Scenario]]:
    """The training suite (100), the validation split (150, 50 per level) and the held-out
    test suite (60, 20 per level), each from its own random stream (adding a split, or a
    block to one, leaves the bytes already written as they were), disjoint by content;
    `manifest` (if given) gets `{"train" | "val" | "test": {level: {"drawn", "rejected"}}}`."""
    cfg = cfg or GeneratorConfig()
    out = {}
    for name, blocks in cfg.blocks().items():
        counts: dict[str, dict[str, int]] = {}
        out[name] = generate_suite(seed, name, blocks, cfg, certify, counts, on_scene)
        if manifest is not None:
            manifest[name] = counts
    return out
