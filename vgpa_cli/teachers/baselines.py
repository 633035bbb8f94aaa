"""The baselines of Table I by name: `make_baseline("direct" | "scripted-push" | "oracle")`.

Scripted controllers (`teachers/scripted.py`) and the privileged oracle (`teachers/oracle.py`) both
act through the env's 5-D action interface; this module only names them, so neither imports
the other's registry.
"""

from __future__ import annotations

from collections.abc import Callable
from typing import Any

from vgpa_cli.teachers.oracle import Oracle
from vgpa_cli.teachers.scripted import DirectPicking, ScriptedPush
from vgpa_cli.errors import VgpaError

BASELINES: dict[str, Callable[[], Any]] = {
    "direct": DirectPicking, "scripted-push": ScriptedPush, "oracle": Oracle,
}


def make_baseline(name: str):
    """A fresh controller by its Table I name."""
    if name not in BASELINES:
        raise VgpaError(f"unknown baseline '{name}' ({', '.join(BASELINES)})")
    return BASELINES[name]()
