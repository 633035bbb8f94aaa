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
— training, DAgger's labels, behaviour cloning's data, a tuning's or a bench's choices, `vgpa
ship`'s seed, every evaluation whose purpose is a choice (`is_choice`: a purpose that starts
with `choose`) — refuses the held-out split (`refuse_held_out`, `refuse_choice_on_held_out`):
docs/design.md §3, "training never sees the test suite". The refusal goes by content, not by
the file's label, and travels with the package:

- `scene_hash` is a scene's physical content (its fruit and the gripper's start; not its id,
  label, level, seed or certificate). The package's own data, `vgpa_cli/data/held_out.json`
  (`HELD_OUT_DATA`, written by `vgpa scenarios gen --package-held-out`), holds the committed
  test split's scenes, and `vgpa_cli/data/held_out_ladder.json` (`LADDER_HELD_OUT_DATA`,
  written by `vgpa scenarios ladder --package-held-out`) the test splits of the ladder's
  generated rungs (its other rungs' test splits are the committed test split's levels), so
  a test scene copied into any folder under another name and label is refused whatever the
  working folder and whatever manifests lie about. The manifest
  beside a suite that is read, `scenarios/manifest.json` under the working folder and
  those named by `VGPA_HELD_OUT` add their own held-out hashes.
- A scene that is nearly a packaged held-out scene is refused too (`near_held_out`,
  the rule in `vgpa_cli.scenarios.near`): after
  the best rigid translation, its target, its gripper's start and each of the held-out
  scene's obstacles within `NEAR_M` (1 mm) in every position and size and `NEAR_DEG` (1°) in
  every angle, obstacles matched as a set, whatever extra obstacles it adds. A scene moved
  by a micrometre, or as a whole by a few millimetres, or given one more fruit far away, has
  another hash but is the same scene to a learner.
"""

from __future__ import annotations

import hashlib
import json
import os
from collections.abc import Iterable, Sequence
from dataclasses import dataclass
from functools import lru_cache
from importlib import resources
from pathlib import Path

from vgpa_cli.errors import VgpaError
from vgpa_cli.scenarios.model import FruitSpec, GripperStart, Scenario
from vgpa_cli.scenarios.near import (  # noqa: F401 - the rule, read here with the guard
    NEAR, NEAR_DEG, NEAR_M, Shapes, near_duplicates,
)

HELD_OUT = "test"
"""The split of the held-out suite Table I is about."""
VALIDATION = "val"
"""The split every choice is made on (docs/design.md §3, "Three splits")."""
SPLITS = ("train", VALIDATION, HELD_OUT)
PHYSICAL = ("target", "obstacles", "gripper_start")
"""The keys of a scenario that make its world (`scene_hash`); the rest are names for it."""
MANIFEST = "manifest.json"
"""The generator's record beside the split folders: per split and level the draws and the
oracle's rejections, and under `content` each split's scene hashes."""
HELD_OUT_ENV = "VGPA_HELD_OUT"
"""More manifests whose held-out scenes are refused (paths joined by the OS's separator)."""
HELD_OUT_DATA = "held_out.json"
"""The package's held-out scenes, in `vgpa_cli/data/` (`held_out_document`): always refused."""
LADDER_HELD_OUT_DATA = "held_out_ladder.json"
"""… and the ladder's (`vgpa_cli.scenarios.ladder`): the test splits of its stand and
peduncle rungs, in a file of its own so that the main test split's stays as it was written."""
PACKAGED = (HELD_OUT_DATA, LADDER_HELD_OUT_DATA)
"""Every packaged file of held-out scenes; the guard refuses the scenes of all of them."""
WRITTEN_BY = {
    HELD_OUT_DATA: "vgpa scenarios gen --out scenarios --seed 0 --package-held-out",
    LADDER_HELD_OUT_DATA: "vgpa scenarios ladder --out scenarios/ladder --seed 0 "
                          "--package-held-out",
}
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
    """The held-out scene hashes: the package's (`HELD_OUT_DATA`), always, and those of every
    known manifest: `scenarios/manifest.json` under the working folder, those beside a
    suite read this process (`register_manifest_of`) and those named by `VGPA_HELD_OUT`."""
    return packaged_held_out().hashes | _manifest_hashes(_manifest_paths())


def _manifest_paths() -> frozenset[Path]:
    paths = set(_KNOWN_MANIFESTS)
    default = Path("scenarios") / MANIFEST
    if default.is_file():
        paths.add(default.resolve())
    paths |= {Path(p).resolve() for p in os.environ.get(HELD_OUT_ENV, "").split(os.pathsep)
              if p}
    return frozenset(paths)


def _manifest_hashes(paths: frozenset[Path]) -> frozenset[str]:
    out: set[str] = set()
    for p in paths:
        out |= set(_one_manifest(p, p.stat().st_mtime_ns if p.is_file() else 0))
    return frozenset(out)


@lru_cache(maxsize=64)
def _one_manifest(path: Path, mtime: int) -> dict[str, str]:
    """The manifest's held-out scenes, hash → id."""
    if not mtime:
        return {}
    try:
        doc = json.loads(path.read_text(encoding="utf-8"))
    except (OSError, json.JSONDecodeError) as e:
        raise VgpaError(f"{path}: the suite manifest cannot be read ({e})") from None
    return {h: sid for sid, h in (doc.get("content") or {}).get(HELD_OUT, {}).items()}


# -- the package's held-out scenes -------------------------------------------------------

@lru_cache(maxsize=4)
def held_out_data_path(name: str = HELD_OUT_DATA) -> Path:
    """Where the package keeps a file of its held-out scenes (`PACKAGED`; by default the
    main test split's, `vgpa_cli/data/held_out.json`)."""
    return Path(str(resources.files("vgpa_cli"))) / "data" / name


def held_out_document(scenarios: Sequence[Scenario], name: str = HELD_OUT_DATA) -> dict:
    """The package's held-out file `name` for the test split `scenarios`: per scene id its
    `scene_hash` and its physical content (`PHYSICAL`, as in its file), from which the
    near-duplicate rule reads its numbers."""
    which = "The held-out test split's scenes" if name == HELD_OUT_DATA else (
        "The held-out test splits of the ladder's stand and peduncle rungs")
    return {
        "about": f"{which}: vgpa refuses to learn or choose on any "
                 f"scene of the same content or {NEAR} of one, whatever its file, label or "
                 f"folder (vgpa_cli/suites.py). Written by `{WRITTEN_BY[name]}`.",
        "split": HELD_OUT,
        "scenes": {s.id: {"hash": scene_hash(s),
                          **{k: s.to_json()[k] for k in PHYSICAL}}
                   for s in sorted(scenarios, key=lambda s: s.id)},
    }


@dataclass(frozen=True)
class HeldOutScenes:
    """The package's held-out scenes (`packaged_held_out`)."""

    hashes: frozenset[str]
    ids: dict[str, str]
    """hash → scene id."""
    shapes: Shapes


def packaged_held_out() -> HeldOutScenes:
    """The package's held-out scenes, of every file of `PACKAGED`, each read once per version
    of the file. A package without one of them is an error: the guard fails closed."""
    return _read_all(tuple(_version(name) for name in PACKAGED))


def packaged_file(name: str = HELD_OUT_DATA) -> HeldOutScenes:
    """The held-out scenes of one packaged file (`PACKAGED`)."""
    return _read_packaged(*_version(name))


def _version(name: str) -> tuple[Path, int]:
    """A packaged file's path and modification time (what its cached reading is keyed by)."""
    path = held_out_data_path(name)
    if not path.is_file():
        raise VgpaError(f"{path}: the package's held-out scenes are missing, so nothing can "
                        "be checked against the test split (reinstall vgpa, or run `"
                        f"{WRITTEN_BY[name]}`)")
    return path, path.stat().st_mtime_ns


@lru_cache(maxsize=4)
def _read_all(versions: tuple[tuple[Path, int], ...]) -> HeldOutScenes:
    """The scenes of several packaged files as one `HeldOutScenes`."""
    parts = [_read_packaged(path, mtime) for path, mtime in versions]
    shapes = [p.shapes for p in parts]
    return HeldOutScenes(
        hashes=frozenset().union(*(p.hashes for p in parts)),
        ids={h: sid for p in parts for h, sid in p.ids.items()},
        shapes=Shapes.joined(shapes))


@lru_cache(maxsize=4)
def _read_packaged(path: Path, mtime: int) -> HeldOutScenes:
    try:
        doc = json.loads(path.read_text(encoding="utf-8"))
        scenes = [_physical(sid, d) for sid, d in doc["scenes"].items()]
        stated = [d["hash"] for d in doc["scenes"].values()]
    except (OSError, ValueError, KeyError, TypeError) as e:
        raise VgpaError(f"{path}: the package's held-out scenes cannot be read ({e!r})") from None
    wrong = [s.id for s, h in zip(scenes, stated) if scene_hash(s) != h]
    if wrong:  # an edited number: the hash would no longer find the scene's copies
        raise VgpaError(f"{path}: the hash of {wrong[0]} is not its content's")
    return HeldOutScenes(hashes=frozenset(stated), ids=dict(zip(stated, (s.id for s in scenes))),
                         shapes=Shapes.of(scenes))


def _physical(sid: str, doc: dict) -> Scenario:
    """A held-out scene from its physical content (its level and seed are not kept: only
    `PHYSICAL` is ever read of it)."""
    return Scenario(id=sid, level="slight", target=FruitSpec.from_json(doc["target"]),
                    obstacles=tuple(FruitSpec.from_json(o) for o in doc["obstacles"]),
                    gripper_start=GripperStart.from_json(doc["gripper_start"]), seed=0,
                    suite=HELD_OUT)


def near_held_out(scenarios: Sequence[Scenario]) -> list[str | None]:
    """Per scenario, the packaged held-out scene it is near (`near_duplicates`), or None."""
    return near_duplicates(scenarios, packaged_held_out().shapes)


# -- the guard ---------------------------------------------------------------------------

def _why_held_out(scenarios: Sequence[Scenario]) -> list[tuple[Scenario, str]]:
    """The held-out scenarios, each with why: its label, its content's hash or its
    nearness to a packaged held-out scene."""
    packaged = packaged_held_out()
    manifests = _manifest_paths()
    hashes = packaged.hashes | _manifest_hashes(manifests)
    near = near_duplicates(scenarios, packaged.shapes)
    out = []
    for s, close in zip(scenarios, near):
        label = f"labelled '{s.suite or 'nothing'}'"
        if s.suite == HELD_OUT:
            out.append((s, f"labelled '{HELD_OUT}'"))
        elif scene_hash(s) in hashes:
            out.append((s, f"{label} but the content of held-out scene "
                           f"{_held_out_id(scene_hash(s), packaged, manifests)}"))
        elif close is not None:
            out.append((s, f"{label} but {NEAR} of held-out scene {close}"))
    return out


def held_out(scenarios: Iterable[Scenario]) -> list[Scenario]:
    """The scenarios that are held-out scenes: labelled `test`, or whose content is a
    held-out scene (`held_out_hashes`) or near a packaged one (`near_held_out`), whatever
    their label."""
    return [s for s, _ in _why_held_out(list(scenarios))]


def refuse_held_out(scenarios: Iterable[Scenario], what: str) -> None:
    """One-line `VgpaError` if any scenario is a held-out scene (`held_out`): `what` says
    what was refused ("training", "expert labels", …)."""
    scenarios = list(scenarios)
    held = _why_held_out(scenarios)
    if held:
        s, how = held[0]
        raise VgpaError(f"{len(held)} of {len(scenarios)} scenarios belong to the held-out "
                        f"'{HELD_OUT}' split (e.g. {s.id}, {how}): {what} never sees the "
                        "test split")


CHOOSING = "choose"
"""How the purpose of an evaluation made to choose begins (`is_choice`): `choose seed:
METHOD` (`vgpa ship`), `choose push arm: NAME` (the push bench), any `--purpose "choose …"`.
Any other purpose (`report: …`, `ladder: …`), or none, is an evaluation that reports."""


def is_choice(purpose: str | None) -> bool:
    """Whether an evaluation of this `purpose` is made to choose (`CHOOSING`)."""
    return bool(purpose) and purpose.strip().lower().startswith(CHOOSING)


def refuse_choice_on_held_out(scenarios: Iterable[Scenario], purpose: str | None) -> None:
    """One-line `VgpaError` if an evaluation made to choose (`is_choice`) would read a
    held-out scene (`refuse_held_out`); an evaluation that reports may."""
    if is_choice(purpose):
        refuse_held_out(scenarios, f"an evaluation made to choose ('{purpose.strip()}')")


def refuse_choice_on_held_out_split(split: str | None, purpose: str | None,
                                    what: str) -> None:
    """The same for a recorded evaluation known only by its split label (`suite_split`,
    several joined by `+`): `what` names it."""
    if is_choice(purpose) and HELD_OUT in (split or "").split("+"):
        raise VgpaError(f"{what} is on the held-out '{HELD_OUT}' split: an evaluation made to "
                        f"choose ('{purpose.strip()}') never reads the test split — choose "
                        f"on scenarios/{VALIDATION}")


def _held_out_id(digest: str, packaged: HeldOutScenes, manifests: frozenset[Path]) -> str:
    """The held-out scene id of a content hash (for the error message)."""
    if digest in packaged.ids:
        return packaged.ids[digest]
    for p in sorted(manifests):
        sid = _one_manifest(p, p.stat().st_mtime_ns if p.is_file() else 0).get(digest)
        if sid:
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
