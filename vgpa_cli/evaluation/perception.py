"""The env an evaluation runs in: the harvest env in a given world, with the chosen perception.

`state` reads fruit positions from the simulator; `camera` runs the RGB-D pipeline with a
detector. Observers come from `vgpa_cli.envs.observers.make_observer` when this build has
it; without it only `state` (ground truth) is available.
"""

from __future__ import annotations

import hashlib
from collections.abc import Sequence
from pathlib import Path

from vgpa_cli.config import WorldConfig
from vgpa_cli.errors import VgpaError
from vgpa_cli.scenarios.model import Scenario

PERCEPTIONS = ("state", "camera")
DETECTORS = ("color", "mask", "yolo")


def make_observer_for(perception: str, detector: str | None = "color", weights=None):
    if perception not in PERCEPTIONS:
        raise VgpaError(f"unknown perception '{perception}' (state or camera)")
    from vgpa_cli.envs import observers

    factory = getattr(observers, "make_observer", None)
    if factory is None:
        if perception == "camera":
            raise VgpaError("camera perception is not available in this build")
        return observers.GroundTruth()
    if perception == "state":
        return factory("state")
    if detector not in DETECTORS:
        raise VgpaError(f"unknown detector '{detector}' ({', '.join(DETECTORS)})")
    return factory("camera", detector=detector, weights=weights)


def make_env(scenarios: Sequence[Scenario], perception: str, detector: str | None = "color",
             weights=None, world: WorldConfig | None = None, shift=None):
    """The harvest env on `scenarios` in `world` (default: the default world), drawing each
    trial's world from `shift` (a `Shift`, a built-in name or a file; None for none)."""
    from vgpa_cli.envs.harvest_env import StrawberryHarvestEnv
    from vgpa_cli.evaluation.shifts import resolve_shift

    return StrawberryHarvestEnv(scenarios=list(scenarios), world_config=world or WorldConfig(),
                                observer=make_observer_for(perception, detector, weights),
                                shift=resolve_shift(shift).shift)


def weights_hash(weights: str | Path | None) -> str | None:
    """What identifies a detector's weights in the results: the SHA-256 (16 hex digits) of
    the file's bytes, so retrained weights under the same path are other weights."""
    if weights is None:
        return None
    p = Path(weights)
    if not p.is_file():
        raise VgpaError(f"weights file not found: {p}")
    h = hashlib.sha256()
    with open(p, "rb") as f:
        for chunk in iter(lambda: f.read(1 << 20), b""):
            h.update(chunk)
    return h.hexdigest()[:16]
