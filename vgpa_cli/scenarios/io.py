"""Reading and writing scenario files and suites."""

from __future__ import annotations

import json
from pathlib import Path

from vgpa_cli.errors import ScenarioError
from vgpa_cli.scenarios.model import Scenario
from vgpa_cli.scenarios.schema import validate


def load_scenario(path: str | Path) -> Scenario:
    """Load and validate one scenario file; a bad file raises one ScenarioError line."""
    p = Path(path)
    if not p.is_file():
        raise ScenarioError(f"{p}: no such scenario file")
    try:
        doc = json.loads(p.read_text(encoding="utf-8"))
    except json.JSONDecodeError as e:
        raise ScenarioError(f"{p}: not valid JSON (line {e.lineno}, column {e.colno}: {e.msg})")
    except UnicodeDecodeError:
        raise ScenarioError(f"{p}: not a text file")
    validate(doc, str(p))
    return Scenario.from_json(doc)


def dumps(scenario: Scenario) -> str:
    """Canonical text of a scenario: sorted keys, fixed rounding, so a seed gives the same bytes."""
    return json.dumps(scenario.to_json(), indent=2, sort_keys=True) + "\n"


def write_scenario(scenario: Scenario, directory: str | Path) -> Path:
    """Write `DIR/<id>.json`."""
    d = Path(directory)
    d.mkdir(parents=True, exist_ok=True)
    return write_scenario_file(scenario, d / f"{scenario.id}.json")


def write_scenario_file(scenario: Scenario, path: str | Path) -> Path:
    """Write `scenario` to `path`, atomically."""
    path = Path(path)
    tmp = path.with_suffix(".json.tmp")
    tmp.write_text(dumps(scenario), encoding="utf-8")
    tmp.replace(path)  # atomic: a killed writer never leaves half a file
    return path


def suite_files(path: str | Path) -> list[Path]:
    """The scenario files of a suite: DIR/*.json, or every *.json below DIR (e.g. the top
    folder written by `vgpa scenarios gen`, holding train/ and test/)."""
    p = Path(path)
    if p.is_file():
        return [p]
    if not p.is_dir():
        raise ScenarioError(f"{p}: no such scenario suite (a folder of scenario .json files)")
    files = sorted(p.glob("*.json")) or sorted(p.rglob("*.json"))
    if not files:
        raise ScenarioError(f"{p}: no scenario files (*.json) in this folder")
    return files


def load_suite(path: str | Path) -> list[Scenario]:
    """All scenarios of a suite, sorted by id; ids must be unique."""
    scenarios = [load_scenario(f) for f in suite_files(path)]
    seen: dict[str, int] = {}
    for s in scenarios:
        if s.id in seen:
            raise ScenarioError(f"{path}: scenario id '{s.id}' appears twice")
        seen[s.id] = 1
    return sorted(scenarios, key=lambda s: s.id)
