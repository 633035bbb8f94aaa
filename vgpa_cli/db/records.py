"""What the `Store` hands out, and what names a run: the run and evaluation records, the code
version a run is stored with, and the label its rows carry."""

from __future__ import annotations

import json
import subprocess
from dataclasses import dataclass
from datetime import datetime
from functools import lru_cache
from pathlib import Path
from typing import Any

from vgpa_cli.db.models import Run
from vgpa_cli.version import __version__


@dataclass(frozen=True)
class RunRecord:
    id: int
    name: str
    method: str
    preset: str
    status: str
    config: dict[str, Any]
    seed: int
    code_version: str
    run_dir: str
    world_config: dict[str, Any] | None
    """The resolved WorldConfig the run trained in (None: a schema-1 run, default world)."""
    settings_from: dict[str, str] | None
    """Where each non-default setting came from (None: not recorded)."""
    started_at: datetime | None
    finished_at: datetime | None
    heartbeat_at: datetime | None
    epochs_done: int
    episodes_done: int
    env_steps: int


@dataclass(frozen=True)
class EvaluationRecord:
    id: int
    method: str
    run_id: int | None
    suite: str
    suite_hash: str | None
    suite_split: str | None
    perception: str
    detector: str | None
    weights: str | None
    shift: str
    shift_params: dict[str, Any] | None
    world_config: dict[str, Any] | None
    calibrate: str
    trials_per_scene: int
    created_at: datetime | None
    finished: bool
    n_trials: int
    purpose: str | None = None
    """What it was made to choose (None: a report)."""


@lru_cache(maxsize=4)
def code_version(root: Path | None = None) -> str:
    """Package version plus the git commit of the source tree, if it is a checkout, and
    `.dirty` when tracked files differ from that commit (the commit alone would then not
    say what ran): `0.1.0+g1a2b3c4d5e6f.dirty`."""
    here = Path(root) if root is not None else Path(__file__).resolve().parent
    commit = _git(here, "rev-parse", "--short=12", "HEAD")
    if not commit:
        return __version__
    dirty = _git(here, "status", "--porcelain", "--untracked-files=no")
    return f"{__version__}+g{commit}" + (".dirty" if dirty else "")


def _git(cwd: Path, *args: str) -> str:
    try:
        out = subprocess.run(["git", *args], cwd=cwd, capture_output=True, text=True,
                             timeout=10)
    except (OSError, subprocess.SubprocessError):
        return ""
    return out.stdout.strip() if out.returncode == 0 else ""



def regime_label(method_name: str, config: dict[str, Any] | None) -> str:
    """How a run's rows are named: its method, with `[randomize NAME]` when it trained under
    domain randomisation — another training regime, never pooled with the method's plain
    seeds (Table I, the robustness table and the epoch frames key rows by this name; the
    method's record and privilege follow the part before the bracket). Reads a stored config
    of either layout (the settings' parts, or the flat fields of a run stored before them)."""
    config = config or {}
    shift = (config.get("run") or {}).get("randomize") or config.get("randomize") or ""
    return f"{method_name}[randomize {Path(shift).stem}]" if shift else method_name


def _json(value: dict[str, Any] | None) -> str | None:
    return None if value is None else json.dumps(value, sort_keys=True, default=str)


def _parse(text: str | None) -> dict[str, Any] | None:
    if not text:
        return None
    try:
        value = json.loads(text)
    except json.JSONDecodeError:
        return None
    return value if isinstance(value, dict) else None


def _run_record(run: Run) -> RunRecord:
    return RunRecord(id=run.id, name=run.name, method=run.method, preset=run.preset,
                     status=run.status, config=_parse(run.config) or {}, seed=run.seed,
                     code_version=run.code_version, run_dir=run.run_dir,
                     world_config=_parse(run.world_config),
                     settings_from=_parse(run.settings_from),
                     started_at=run.started_at, finished_at=run.finished_at,
                     heartbeat_at=run.heartbeat_at, epochs_done=run.epochs_done,
                     episodes_done=run.episodes_done, env_steps=run.env_steps)
