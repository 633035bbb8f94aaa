from __future__ import annotations

import os
from pathlib import Path

import pytest

os.environ.setdefault("VGPA_DEBUG", "0")
# trials in this process by default, so a test that watches them (a patched reset, a
# counter) sees them; the workers have tests of their own, which ask for them by number
os.environ.setdefault("VGPA_WORKERS", "1")

from vgpa_cli.scenarios.generator import generate_suites  # noqa: E402
from vgpa_cli.scenarios.model import FruitSpec, GripperStart, Scenario  # noqa: E402


@pytest.fixture(scope="session")
def suites():
    """The committed seed-0 suites (what `vgpa scenarios gen --seed 0` writes, certified)."""
    from vgpa_cli.scenarios.io import load_suite

    root = Path(__file__).resolve().parents[1] / "scenarios"
    if (root / "train").is_dir() and (root / "test").is_dir():
        return {name: load_suite(root / name) for name in ("train", "val", "test")}
    return generate_suites(0)


def make_scenario(obstacles=(), start=(0.0, 0.0, 0.80), target_length=0.08, sid="hand"):
    """A hand-built scenario: a 31 mm, 18 g target on an 8 cm stem at x = y = 0."""
    target = FruitSpec(attach=(0.0, 0.0, 1.0), peduncle_length=target_length, diameter=0.031,
                       mass=0.018)
    return Scenario(id=sid, level="slight", target=target, obstacles=tuple(obstacles),
                    gripper_start=GripperStart(start), seed=0)


def beneath_obstacle(offset_x=0.004, gap=0.004, target_length=0.08):
    r_t, r_o = 0.0155, 0.011
    return FruitSpec(attach=(offset_x, 0.0, 1.0),
                     peduncle_length=target_length + r_t + r_o + gap, diameter=2 * r_o,
                     mass=0.007, color=(0.5, 0.8, 0.3), placement="beneath")


COMMITTED = Path(__file__).resolve().parents[1] / "scenarios"
"""The committed, certified suites (`scenarios/train`, `scenarios/test`)."""
THREE = ["test-slight-000", "test-moderate-000", "test-dense-000"]


def copy_scenes(dst: Path, ids, split: str = "test", certified: bool = True) -> Path:
    """A small suite in `dst`: the committed scenes `ids` of `split` (without their
    certificates with `certified=False`, as a user's own scenes)."""
    import json

    dst.mkdir(parents=True, exist_ok=True)
    for sid in ids:
        doc = json.loads((COMMITTED / split / f"{sid}.json").read_text())
        if not certified:
            doc.pop("certificate", None)
        (dst / f"{sid}.json").write_text(json.dumps(doc, indent=2, sort_keys=True) + "\n")
    return dst


@pytest.fixture()
def suite3(tmp_path):
    """Three committed test scenes, one per level."""
    return copy_scenes(tmp_path / "s3", THREE)


def hand_eval(store, method, scen, shift, oks, perception="camera", run_id=None,
              suite="scenarios/test", calibrate="none", world_config=None):
    """A finished evaluation of the scenes `scen` (recorded as the suite in folder `suite`,
    in the world `world_config`, default: none recorded) whose trial 0 of each scene
    succeeds as `oks` says."""
    from vgpa_cli.evaluation.shifts import resolve_shift
    from vgpa_cli.suites import suite_hash, suite_split

    spec = resolve_shift(shift)
    eid = store.create_evaluation(method, str(suite), perception, 1, run_id=run_id,
                                  detector="color" if perception == "camera" else None,
                                  suite_hash=suite_hash(scen), suite_split=suite_split(scen),
                                  shift=spec.name, shift_params=spec.params,
                                  calibrate=calibrate, world_config=world_config)
    for s, ok in zip(scen, oks):
        store.add_trial(eid, scenario_id=s.id, level=s.level, trial=0, success=ok,
                        failure_reason=None if ok else "timeout", harvest_time_s=3.0,
                        sim_time_s=2.5, compute_time_s=0.5, steps=60)
    store.finish_evaluation(eid)
    return eid
