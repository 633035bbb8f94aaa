"""Module names before issue 30's reorganisation, for reading files written before it.

A checkpoint or a shipped policy written by SB3 or pickle names the classes it holds by
their module (`vgpa_cli.agents.paes.PaesSchedule`, `vgpa_cli.agents.asymmetric.
AsymmetricPolicy`, …). Those modules have moved (`methods/`, `rl/`, `teachers/`, `envs/`);
`old_module_names()` lets the unpickler find them under their old names for the length of
one load, and nowhere else: no old import path works in code.
"""

from __future__ import annotations

import sys
from collections.abc import Iterator
from contextlib import contextmanager
from importlib import import_module

LEGACY_MODULES = {
    "vgpa_cli.agents.asymmetric": "vgpa_cli.rl.asymmetric",
    "vgpa_cli.agents.sb3_adapter": "vgpa_cli.rl.sb3_adapter",
    "vgpa_cli.agents.diol": "vgpa_cli.methods.vgpa.diol",
    "vgpa_cli.agents.paes": "vgpa_cli.rl.paes",
    "vgpa_cli.methods.vgpa.paes": "vgpa_cli.rl.paes",
    "vgpa_cli.agents.vision_guidance": "vgpa_cli.methods.vgpa.vision_guidance",
    "vgpa_cli.agents.hac": "vgpa_cli.methods.hac.agent",
    "vgpa_cli.agents.flat": "vgpa_cli.methods.flat.agent",
    "vgpa_cli.agents.demo": "vgpa_cli.methods.imitation.demo",
    "vgpa_cli.agents.finetune": "vgpa_cli.rl.ibrl",
    "vgpa_cli.methods.imitation.finetune": "vgpa_cli.rl.ibrl",
    "vgpa_cli.training.curriculum": "vgpa_cli.methods.vgpa.curriculum",
}
"""Old module → where its classes live now (the modules whose objects are pickled: SB3's
policy class and PAES schedule, the curriculum's starts, the policy classes of HAC, flat,
DDPGfD and fine-tuning)."""


@contextmanager
def old_module_names() -> Iterator[None]:
    """While open, `LEGACY_MODULES`' old names resolve to the moved modules (for unpickling);
    on exit they are gone again."""
    added = []
    for old, new in LEGACY_MODULES.items():
        if old not in sys.modules:
            sys.modules[old] = import_module(new)
            added.append(old)
    try:
        yield
    finally:
        for old in added:
            sys.modules.pop(old, None)
