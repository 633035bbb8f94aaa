"""What a scenario suite *is*: its content hash and the split its scenarios belong to.

A folder name says where a suite lies, not what is in it: `vgpa scenarios gen` run again with
another seed, or after a change to the generator, writes different scenes under the same
`scenarios/test`. Results are therefore keyed by `suite_hash`, the SHA-256 of the suite's
canonical scenario content, so a regenerated suite is a new suite and Table I never pools
trials of two different sets of scenes.

- Canonical content = each scenario as the world is built from it (`Scenario.to_json()`:
  sorted keys, fixed rounding), the scenarios ordered by id. Formatting of a file does not
  change the hash; any number that reaches the simulator does.
- Keys in `NOT_CONTENT` are left out: a `certificate` (the oracle's proof that a scene is
  solvable) says something *about* a scene, not what the scene is, so certifying a suite does
  not make it a new suite.

Every scenario names its split (`suite`: `train` or `test`). Training refuses a suite that
holds any scenario of the held-out split (`check_training_suite`): DESIGN §3, "training
never sees the test suite".
"""

from __future__ import annotations

import hashlib
import json
from collections.abc import Sequence
from pathlib import Path

from vgpa_cli.errors import VgpaError
from vgpa_cli.scenarios.model import Scenario

HELD_OUT = "test"
"""The split of the held-out suite Table I is about."""
NOT_CONTENT = ("certificate",)
"""Scenario keys that describe a scene without being part of it (see the module doc)."""
SHORT = 12
"""Hex digits of a suite hash shown in tables and headings."""


def scenario_content(scenario: Scenario) -> str:
    """The canonical text of one scenario's content (what the world is built from)."""
    doc = {k: v for k, v in scenario.to_json().items() if k not in NOT_CONTENT}
    return json.dumps(doc, sort_keys=True, separators=(",", ":"))


def suite_hash(scenarios: Sequence[Scenario]) -> str:
    """SHA-256 (hex) of a suite's canonical content; the order the scenarios come in does
    not matter, their ids do."""
    h = hashlib.sha256()
    for s in sorted(scenarios, key=lambda s: s.id):
        h.update(scenario_content(s).encode("utf-8"))
        h.update(b"\n")
    return h.hexdigest()


def suite_split(scenarios: Sequence[Scenario]) -> str:
    """The split the suite's scenarios belong to: `train`, `test`, several joined by `+`
    (a folder holding both), or '' when the files do not say."""
    return "+".join(sorted({s.suite for s in scenarios if s.suite}))


def check_training_suite(scenarios: Sequence[Scenario], where: str | Path) -> None:
    """Refuse to train on scenarios of the held-out split (one-line `VgpaError`)."""
    held = sorted(s.id for s in scenarios if s.suite == HELD_OUT)
    if held:
        raise VgpaError(f"{where}: {len(held)} of {len(scenarios)} scenarios belong to the "
                        f"held-out '{HELD_OUT}' split (e.g. {held[0]}); training never sees "
                        "the test suite — train on scenarios/train")


def short(digest: str | None) -> str:
    """A suite hash as shown to people."""
    return (digest or "")[:SHORT]
