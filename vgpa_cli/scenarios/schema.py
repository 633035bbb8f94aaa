"""The JSON schema of a scenario file, and the one-line error a bad file gets."""

from __future__ import annotations

from typing import Any

import jsonschema

from vgpa_cli.errors import ScenarioError
from vgpa_cli.scenarios.model import LEVELS, MOUNTS, SCHEMA_VERSION

_VEC3 = {"type": "array", "items": {"type": "number"}, "minItems": 3, "maxItems": 3}
_FRUIT = {
    "type": "object",
    "required": ["attach", "peduncle_length", "diameter", "mass"],
    "additionalProperties": False,
    "properties": {
        "attach": _VEC3,
        "peduncle_length": {"type": "number", "exclusiveMinimum": 0.01, "maximum": 0.30},
        "diameter": {"type": "number", "exclusiveMinimum": 0.005, "maximum": 0.08},
        "mass": {"type": "number", "exclusiveMinimum": 0.0, "maximum": 0.2},
        "color": {"type": "array", "items": {"type": "number", "minimum": 0, "maximum": 1},
                  "minItems": 3, "maxItems": 3},
        "placement": {"enum": ["target", "beneath", "side", "behind"]},
        "mount": {"enum": list(MOUNTS)},
    },
}
_PLAN = {"type": ["object", "null"]}
_CERTIFICATE = {
    "type": "object",
    "required": ["trials"],
    "additionalProperties": False,
    "properties": {
        "oracle": {"type": "integer", "minimum": 1},
        "trials": {"type": "array", "items": {
            "type": "object",
            "required": ["trial", "solved", "plan", "rollouts"],
            "additionalProperties": False,
            "properties": {"trial": {"type": "integer", "minimum": 0},
                           "solved": {"type": "boolean"}, "plan": _PLAN,
                           "rollouts": {"type": "integer", "minimum": 0}},
        }},
    },
}
SCENARIO_SCHEMA: dict[str, Any] = {
    "$schema": "https://json-schema.org/draft/2020-12/schema",
    "title": "vgpa scenario",
    "type": "object",
    "required": ["id", "level", "seed", "target", "obstacles", "gripper_start"],
    "additionalProperties": False,
    "properties": {
        "schema_version": {"const": SCHEMA_VERSION},
        "id": {"type": "string", "pattern": "^[A-Za-z0-9_.-]+$", "minLength": 1},
        "level": {"enum": list(LEVELS)},
        "suite": {"type": "string"},
        "seed": {"type": "integer", "minimum": 0},
        "target": _FRUIT,
        "obstacles": {"type": "array", "items": _FRUIT, "maxItems": 12},
        "gripper_start": {
            "type": "object",
            "required": ["position"],
            "additionalProperties": False,
            "properties": {"position": _VEC3, "roll": {"type": "number"},
                           "pitch": {"type": "number"}},
        },
        "certificate": _CERTIFICATE,
    },
}
_VALIDATOR = jsonschema.Draft202012Validator(SCENARIO_SCHEMA)


def field_path(path) -> str:
    """['obstacles', 0, 'mass'] → 'obstacles[0].mass'."""
    out = ""
    for part in path:
        out += f"[{part}]" if isinstance(part, int) else (f".{part}" if out else str(part))
    return out or "(top level)"


def validate(doc: Any, source: str) -> None:
    """Raise ScenarioError naming `source` and the first bad field."""
    errors = sorted(_VALIDATOR.iter_errors(doc), key=lambda e: (len(e.absolute_path), e.path))
    if not errors:
        return
    e = errors[0]
    where = field_path(e.absolute_path)
    if e.validator == "required":
        missing = [r for r in e.validator_value if r not in (e.instance or {})]
        name = f"{where}.{missing[0]}" if where != "(top level)" else missing[0]
        raise ScenarioError(f"{source}: field '{name}': is missing")
    if e.validator == "additionalProperties":
        raise ScenarioError(f"{source}: field '{where}': {e.message}")
    raise ScenarioError(f"{source}: field '{where}': {e.message}")
