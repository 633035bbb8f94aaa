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

Every scenario names its split (`suite`: `train`, `val` or `test`). What learns or chooses
— training, DAgger's labels, behaviour cloning's data, a tuning's or a bench's choices —
refuses the held-out split (`refuse_held_out`): DESIGN §3, "training never sees the test
suite". The refusal goes by content, not by the file's label: `scene_hash` is a scene's
physical content (its fruit and the gripper's start; not its id, label, level, seed or
certificate), and the generator's manifest lists the held-out split's scene hashes, so a
test scene copied into another folder under another name and label is still refused.
"""

from __future__ import annotations

import hashlib
import json
import os
from collections.abc import Iterable, Sequence
from functools import lru_cache
from pathlib import Path

from vgpa_cli.errors import VgpaError
from vgpa_cli.scenarios.model import Scenario

HELD_OUT = "test"
"""The split of the held-out suite Table I is about."""
VALIDATION = "val"
"""The split every choice is made on (DESIGN §3, "Three splits")."""
SPLITS = ("train", VALIDATION, HELD_OUT)
PHYSICAL = ("target", "obstacles", "gripper_start")
"""The keys of a scenario that make its world (`scene_hash`); the rest are names for it."""
MANIFEST = "manifest.json"
"""The generator's record beside the split folders: per split and level the draws and the
oracle's rejections, and under `content` each split's scene hashes."""
HELD_OUT_ENV = "VGPA_HELD_OUT"
"""More manifests whose held-out scenes are refused (paths joined by the OS's separator)."""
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


@lru_cache(maxsize=4096)
def scene_hash(scenario: Scenario) -> str:
    """SHA-256 (hex) of a scene's physical content (`PHYSICAL`): equal for a scene copied
    under another id, label, level or seed."""
    doc = scenario.to_json()
    text = json.dumps({k: doc[k] for k in PHYSICAL}, sort_keys=True, separators=(",", ":"))
    return hashlib.sha256(text.encode("utf-8")).hexdigest()


def content_manifest(suites: dict[str, Sequence[Scenario]]) -> dict[str, dict[str, str]]:
    """The manifest's `content` table: per split, scene id → `scene_hash`."""
    return {name: {s.id: scene_hash(s) for s in sorted(scenes, key=lambda s: s.id)}
            for name, scenes in suites.items()}


_KNOWN_MANIFESTS: set[Path] = set()


def register_manifest_of(folder: str | Path) -> None:
    """Also refuse the held-out scenes of the manifest beside `folder` (a split folder read
    for training or evaluation: `scenarios/train` → `scenarios/manifest.json`)."""
    p = Path(folder)
    for m in (p.parent / MANIFEST, p / MANIFEST):
        if m.is_file():
            _KNOWN_MANIFESTS.add(m.resolve())


def held_out_hashes() -> frozenset[str]:
    """The held-out scene hashes of every known manifest: `scenarios/manifest.json` under
    the working folder, those beside a suite read this process (`register_manifest_of`)
    and those named by `VGPA_HELD_OUT`."""
    paths = set(_KNOWN_MANIFESTS)
    default = Path("scenarios") / MANIFEST
    if default.is_file():
        paths.add(default.resolve())
    paths |= {Path(p).resolve() for p in os.environ.get(HELD_OUT_ENV, "").split(os.pathsep)
              if p}
    return _manifest_hashes(frozenset(paths))


def _manifest_hashes(paths: frozenset[Path]) -> frozenset[str]:
    out: set[str] = set()
    for p in paths:
        out |= _one_manifest(p, p.stat().st_mtime_ns if p.is_file() else 0)
    return frozenset(out)


@lru_cache(maxsize=64)
def _one_manifest(path: Path, mtime: int) -> frozenset[str]:
    if not mtime:
        return frozenset()
    try:
        doc = json.loads(path.read_text(encoding="utf-8"))
    except (OSError, json.JSONDecodeError) as e:
        raise VgpaError(f"{path}: the suite manifest cannot be read ({e})") from None
    return frozenset((doc.get("content") or {}).get(HELD_OUT, {}).values())


def held_out(scenarios: Iterable[Scenario]) -> list[Scenario]:
    """The scenarios that are held-out scenes: labelled `test`, or whose content is a
    held-out scene of a known manifest, whatever their label."""
    hashes = held_out_hashes()
    return [s for s in scenarios if s.suite == HELD_OUT or scene_hash(s) in hashes]


def refuse_held_out(scenarios: Iterable[Scenario], what: str) -> None:
    """One-line `VgpaError` if any scenario is a held-out scene (`held_out`): `what` says
    what was refused ("training", "expert labels", …)."""
    scenarios = list(scenarios)
    held = held_out(scenarios)
    if held:
        s = held[0]
        how = (f"labelled '{HELD_OUT}'" if s.suite == HELD_OUT else
               f"labelled '{s.suite or 'nothing'}' but the content of held-out scene "
               f"{_held_out_id(scene_hash(s))}")
        raise VgpaError(f"{len(held)} of {len(scenarios)} scenarios belong to the held-out "
                        f"'{HELD_OUT}' split (e.g. {s.id}, {how}): {what} never sees the "
                        "test split")


def _held_out_id(digest: str) -> str:
    """The held-out scene id of a content hash (for the error message)."""
    for p in sorted(_KNOWN_MANIFESTS | {Path("scenarios", MANIFEST).resolve()}):
        if p.is_file():
            content = (json.loads(p.read_text(encoding="utf-8")).get("content") or {})
            for sid, h in content.get(HELD_OUT, {}).items():
                if h == digest:
                    return sid
    return digest[:SHORT]


def check_training_suite(scenarios: Sequence[Scenario], where: str | Path) -> None:
    """Refuse to train on held-out scenes (`refuse_held_out`), naming the folder."""
    register_manifest_of(where)
    try:
        refuse_held_out(scenarios, "training")
    except VgpaError as e:
        raise VgpaError(f"{where}: {e} — train on scenarios/train") from None


def short(digest: str | None) -> str:
    """A suite hash as shown to people."""
    return (digest or "")[:SHORT]
