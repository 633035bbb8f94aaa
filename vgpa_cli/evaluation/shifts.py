"""What an evaluation records of a domain shift: its name and its resolved distribution.

A shift (`vgpa_cli.sim.shift`) is given by a built-in name or a TOML file. An evaluation
stores

- `shift`: the name rows are shown and selected by — the built-in name (`camera-pose`), or
  for a user's file its stem and the digest of what it resolves to (`my-shift@1a2b3c4d`), so
  a file never takes a built-in's name and two files of one name but other ranges never
  share a row; '' is no shift;
- `shift_params`: the resolved distribution (includes merged: what the trials were drawn
  from), its description and the file it came from, as JSON.

`shift_digest` is the SHA-256 (8 hex digits) of the ranges alone — not of the file's path,
formatting or description — so Table I keys a row by name *and* distribution: a built-in
whose ranges a later commit changes makes a new row rather than pooling with the old.
"""

from __future__ import annotations

import hashlib
import json
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from vgpa_cli.sim.shift import BUILT_IN, NO_SHIFT, Shift, load_shift

NAME_LENGTH = 64
"""The width of `evaluations.shift`."""
SENSOR_SECTIONS = ("camera", "depth", "light")
"""Sections that act on rendered frames only: under `state` perception they reach no policy."""


@dataclass(frozen=True)
class ShiftSpec:
    """A shift as an evaluation runs and records it (all empty for no shift)."""

    shift: Shift | None
    name: str
    params: dict[str, Any] | None

    @property
    def digest(self) -> str:
        return shift_digest(self.params)

    @property
    def sensor_only(self) -> bool:
        """True for a shift of the camera, depth and light only (nothing physical)."""
        return self.shift is not None and all(
            k.split(".")[0] in SENSOR_SECTIONS for k in self.shift.ranges)


NONE = ShiftSpec(None, "", None)


def resolve_shift(spec: ShiftSpec | Shift | str | Path | None) -> ShiftSpec:
    """The shift of `spec` (a built-in name, a TOML file, a loaded `Shift`; None, '' or
    `none` for no shift), validated: a bad name or file raises `ConfigError` (one line)."""
    if isinstance(spec, ShiftSpec):
        return spec
    if spec is None or str(spec) in ("", NO_SHIFT):
        return NONE
    shift = load_shift(spec)
    assert shift is not None
    params = shift_params(shift)
    built_in = shift.name in BUILT_IN and shift.source.endswith("(built in)")
    name = shift.name if built_in else \
        f"{shift.name[:NAME_LENGTH - 9]}@{shift_digest(params)}"
    return ShiftSpec(shift, name, params)


def shift_params(shift: Shift) -> dict[str, Any]:
    """The resolved distribution of `shift` as JSON-able data: `ranges` (`section.key` →
    lo, hi, log), `description`, `source`."""
    return {"ranges": {k: {"lo": r.lo, "hi": r.hi, "log": r.log}
                       for k, r in sorted(shift.ranges.items())},
            "description": shift.description, "source": shift.source}


def shift_digest(params: dict[str, Any] | str | None) -> str:
    """8 hex digits of the SHA-256 of a shift's ranges ('' for none or for parameters not
    recorded: a shifted evaluation of schema 2 before `vgpa eval --shift`)."""
    if isinstance(params, str):
        try:
            params = json.loads(params)
        except json.JSONDecodeError:
            return ""
    if not params or "ranges" not in params:
        return ""
    text = json.dumps(params["ranges"], sort_keys=True, separators=(",", ":"))
    return hashlib.sha256(text.encode()).hexdigest()[:8]
