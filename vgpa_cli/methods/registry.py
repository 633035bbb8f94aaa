"""Each method's code, linked by imports the house's contracts see.

A method is one packaged record (`vgpa_cli/data/methods/<name>.toml`: who it is, what its
name stands for, the settings its row trained with) and, here, its code: the training loop,
the loader that turns a run into an evaluation controller, and the start of its low level
(`training.contract.LowLevelStart`), or a baseline's controller factory. The records once
named their code by dotted strings, which no import contract could see; now every link is
an import of this module, and the harness (`training.methods`, below this layer) reaches
the table through `training.methods.code`, which imports this module on first use.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass
from typing import Any

from vgpa_cli.methods.flat.agent import load_flat_controller
from vgpa_cli.methods.flat.loop import train_flat
from vgpa_cli.methods.hac.agent import load_hac_controller
from vgpa_cli.methods.hac.loop import train_hac
from vgpa_cli.methods.imitation.start import START
from vgpa_cli.methods.vgpa.algorithm1 import train_vgpa
from vgpa_cli.methods.vgpa.loaders import load_vgpa_controller
from vgpa_cli.methods.vgpa.pretrained import load_pretrained
from vgpa_cli.teachers.baselines import make_baseline


@dataclass(frozen=True)
class MethodCode:
    loop: Callable[..., Any] | None = None
    """The training loop (`training.contract.TrainFunction`)."""
    loader: Callable[[Any], Any] | None = None
    """A run record → its evaluation controller."""
    start: Any = None
    """The `LowLevelStart` of a method whose low level starts from demonstrations."""
    factory: Callable[[str], Any] | None = None
    """A baseline's controller, by its name."""


_VGPA = MethodCode(train_vgpa, load_vgpa_controller)
_IMITATION = MethodCode(train_vgpa, load_vgpa_controller, START)
_BASELINE = MethodCode(factory=make_baseline)

CODE: dict[str, MethodCode] = {
    "vgpa": _VGPA, "no-vg": _VGPA, "no-paes": _VGPA,
    "vgpa-demo": _IMITATION, "vgpa-dagger": _IMITATION, "vgpa-ibrl": _IMITATION,
    "vgpa-dagger-ft": _IMITATION,
    "hac": MethodCode(train_hac, load_hac_controller),
    "flat": MethodCode(train_flat, load_flat_controller),
    "direct": _BASELINE, "scripted-push": _BASELINE, "oracle": _BASELINE,
}
"""Every method's code, by its name (a test checks it matches the packaged records)."""

SHIPPED = load_pretrained
"""The loader of the policy shipped with the package (`vgpa eval --pretrained`)."""
