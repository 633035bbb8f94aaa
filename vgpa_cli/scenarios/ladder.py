"""The learnability ladder (docs/design.md §3, issue 32): scenario families from the easiest
push to the real task, each split into train / val / test like the suites.

1. `stand`: the target and one unripe fruit beneath it, in the grasp's way (the lower-middle
   region, as a `slight` cluster's beneath obstacle), the obstacle on a stand
   (`FruitSpec.mount`): pushed aside, it stays where it was pushed; no other fruit.
2. `peduncle`: the same scenes with the obstacle on its usual compliant peduncle (pushed
   aside, it swings back when released).
3. – 5. `slight`, `moderate`, `dense`: the committed suites' levels themselves, each split's
   scenes of that level, byte for byte (`level_rung`). So the ladder's top rungs are the
   scenes Table I is measured on, its `test` rungs are the package's held-out test split,
   and nothing of the real task is drawn twice.

**The first two rungs are paired**: one draw makes both, scene k of a split of `stand` and
scene k of that split of `peduncle` are the same fruit at the same places with the same seed
(so the same trial starts), and differ only in the obstacle's mount. A learner's step from
rung 1 to rung 2 then measures the spring-back alone. A draw is kept only if the oracle
certifies both scenes at every trial start; the manifest counts per rung the draws, those in
which that rung's scene was not solved (`rejected`) and those thrown away for either
(`redrawn`).

**Their geometry is the slight level's beneath variant, moved nearer the axis**: the
obstacle's lateral offset is drawn from `LadderConfig.beneath_offset` (11–20 mm, stratified
within each split), where a cup rising straight under the target swallows it (world.md: a
beneath obstacle nearer than 20 mm to the axis is always swallowed, one at 25 mm or more is
deflected by the wall), so that a push is needed on every scene rather than on a third of
them. The scenes' `level` is `slight` (the level-keyed noise model and tables read them as
slight clusters, which they are); the rung is in the id (`train-stand-007`) and the folder.

Each split draws from its own stream (`SeedSequence([seed, split, LADDER_STREAM])`), none of
the suites' streams, so the same seed writes the same bytes and the splits are disjoint.
"""

from __future__ import annotations

import dataclasses
from collections.abc import Callable, Iterator
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from vgpa_cli.scenarios.generator import (
    Certifier, GeneratorConfig, draw_certified, generate_scenario,
)
from vgpa_cli.scenarios.io import load_suite
from vgpa_cli.scenarios.model import LEVELS, Scenario

PAIRED = ("stand", "peduncle")
"""The ladder's generated rungs, drawn together (the obstacle's mount is the rung's name)."""
RUNGS = (*PAIRED, *LEVELS)
"""The ladder's rungs, easiest first."""
SPLITS = ("train", "val", "test")
LADDER_STREAM = 32
"""The third word of the paired rungs' seed sequence (issue 32): no suite's stream has one."""
_SPLIT_STREAM = {"train": 0, "test": 1, "val": 2}
"""As the suites number them (`generate_suite`)."""


@dataclass(frozen=True)
class LadderConfig:
    """The paired rungs' sizes and geometry."""

    train_count: int = 60
    """Scenes per paired rung in `train`: what a learner of one rung trains on."""
    val_count: int = 30
    """… in `val`, the split every choice on the ladder is made on."""
    test_count: int = 30
    """… in `test`, held out (`vgpa_cli/data/held_out_ladder.json`)."""
    beneath_offset: tuple[float, float] = (0.011, 0.020)
    """The obstacle's lateral offset from the target's axis (m): the near part of the
    suites' 11–40 mm, where direct picking swallows it (see the module doc)."""
    generator: GeneratorConfig = field(default_factory=GeneratorConfig)
    """Every other number of a draw: the suites' (sizes, masses, stems, gaps, the start)."""

    def counts(self) -> dict[str, int]:
        return {"train": self.train_count, "val": self.val_count, "test": self.test_count}

    def scene_config(self) -> GeneratorConfig:
        return dataclasses.replace(self.generator, beneath_offset=self.beneath_offset)


def rung_id(split: str, rung: str, k: int) -> str:
    return f"{split}-{rung}-{k:03d}"


def mounted(base: Scenario, rung: str) -> Scenario:
    """`base` (a one-obstacle draw) as the scene of paired rung `rung`: its id names the rung
    and its obstacle stands on the rung's mount."""
    split, _, k = base.id.split("-")
    return dataclasses.replace(
        base, id=rung_id(split, rung, int(k)),
        obstacles=tuple(dataclasses.replace(o, mount=rung) for o in base.obstacles))


def iter_paired(seed: int, split: str, cfg: LadderConfig | None = None,
                certify: Certifier | None = None,
                tallies: dict[str, dict[str, int]] | None = None,
                ) -> Iterator[dict[str, Scenario]]:
    """The paired rungs' scenes of `split`, slot by slot: `{"stand": s, "peduncle": p}`.
    The obstacle's offset is stratified over the split (slot k of n gets its own 1/n of
    `beneath_offset`, in a random order). With `certify`, a draw either scene of which the
    oracle cannot solve at every trial start is redrawn; `tallies[rung]` counts (see the
    module doc). Lazy: the first k slots of a split are its first k whatever follows."""
    cfg = cfg or LadderConfig()
    scene_cfg = cfg.scene_config()
    n = cfg.counts()[split]
    rng = np.random.default_rng(np.random.SeedSequence([seed, _SPLIT_STREAM[split],
                                                        LADDER_STREAM]))
    tallies = tallies if tallies is not None else {}
    for rung in PAIRED:
        tallies.setdefault(rung, {"drawn": 0, "rejected": 0, "redrawn": 0})
    strata = rng.permutation(n)
    for k in range(n):
        u = (float(strata[k]) + float(rng.random())) / n
        base_id = rung_id(split, "pair", k)

        def draw(u: float = u, base_id: str = base_id) -> list[Scenario]:
            base = generate_scenario(rng, "slight", base_id, split, scene_cfg, rho_quantile=u,
                                     variant=False)  # slight's beneath variant
            return [mounted(base, rung) for rung in PAIRED]

        group = draw_certified(draw, certify, [tallies[r] for r in PAIRED],
                               rung_id(split, "/".join(PAIRED), k))
        yield dict(zip(PAIRED, group))


def generate_paired(seed: int, cfg: LadderConfig | None = None,
                    certify: Certifier | None = None, manifest: dict | None = None,
                    on_scene: Callable[[Scenario], None] | None = None,
                    ) -> dict[str, dict[str, list[Scenario]]]:
    """Every split of the paired rungs: `{rung: {split: scenes}}`; `manifest` (if given)
    gets `{rung: {split: {"slight": {"drawn", "rejected", "redrawn"}}}}`, the suites'
    manifest layout per rung."""
    cfg = cfg or LadderConfig()
    out: dict[str, dict[str, list[Scenario]]] = {r: {} for r in PAIRED}
    for split in SPLITS:
        tallies: dict[str, dict[str, int]] = {}
        for r in PAIRED:
            out[r][split] = []
        for pair in iter_paired(seed, split, cfg, certify, tallies):
            for r, s in pair.items():
                out[r][split].append(s)
                if on_scene is not None:
                    on_scene(s)
        if manifest is not None:
            for r in PAIRED:
                manifest.setdefault(r, {})[split] = {"slight": tallies[r]}
    return out


def level_rung(suites: str | Path, level: str) -> dict[str, list[Scenario]]:
    """Rung `level` of the ladder: each split's scenes of that level in the suites folder
    `suites` (holding train/, val/ and test/), as they are."""
    return {split: [s for s in load_suite(Path(suites) / split) if s.level == level]
            for split in SPLITS}
