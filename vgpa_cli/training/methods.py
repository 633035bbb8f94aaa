"""Every method vgpa can train or evaluate, one record each: the method registry.

A `Method` is the whole identity of a Table I row's method: how it trains (its loop, a
`training.contract.TrainFunction`), how a trained run becomes an evaluation controller (its
loader), the config switches the name stands for (`forces`), and whether it is privileged
(it sees what a robot cannot: the `oracle`'s true state and planning in a copy of the
world). Baselines are methods too: nothing to train, a factory instead of a loader.

A config that contradicts its method — `--method vgpa` with `paes = false` — is refused
(`method_config`, one line naming the method that config really is), so a stored run's
`method` always says what it trained (DESIGN §6). Code is referred to by dotted name and
imported only when used, so the registry can be read (CLI choices, Table I labels) without
loading torch, and a baseline added to `agents.baselines.BASELINES` needs only its record here.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from importlib import import_module
from pathlib import Path
from typing import TYPE_CHECKING, Any

from vgpa_cli.errors import VgpaError

if TYPE_CHECKING:
    from vgpa_cli.config import WorldConfig
    from vgpa_cli.training.config import TrainConfig

TRAINED, BASELINE = "trained", "baseline"


@dataclass(frozen=True)
class Method:
    name: str
    kind: str
    """`trained` (vgpa train --method) or `baseline` (vgpa eval --baseline)."""
    summary: str
    train: str = ""
    """Dotted `module:function` of its training loop (trained methods)."""
    loader: str = ""
    """Dotted `module:function` turning a run record into an evaluation controller."""
    forces: dict[str, Any] = field(default_factory=dict)
    """TrainConfig fields the name stands for; a config may not set them otherwise."""
    privileged: bool = False
    """Sees what a robot cannot (Table I labels its rows so)."""

    def train_function(self):
        if self.kind != TRAINED:
            raise VgpaError(f"'{self.name}' is a baseline: nothing to train "
                            f"(vgpa eval --baseline {self.name})")
        return _resolve(self.train)

    def controller(self, record: Any = None):
        """A fresh evaluation controller: a baseline's, or a trained run's (`record`)."""
        if self.kind == BASELINE:
            return _resolve("vgpa_cli.agents.baselines:make_baseline")(self.name)
        return _resolve(self.loader)(record)

    @property
    def label(self) -> str:
        """The name as Table I shows it."""
        return f"{self.name} (privileged)" if self.privileged else self.name


_VGPA_TRAIN = "vgpa_cli.training.algorithm1:train_vgpa"
_VGPA_LOAD = "vgpa_cli.agents.controller:load_vgpa_controller"
_PLAIN = {"vision_guidance": False, "paes": False, "demo": False, "imitation": ""}

METHODS: dict[str, Method] = {m.name: m for m in (
    Method("vgpa", TRAINED, "VGPA: DIOL high level, DDPG+HER low level with PAES, vision "
           "guidance (Algorithm 1)", _VGPA_TRAIN, _VGPA_LOAD,
           {"vision_guidance": True, "paes": True, "demo": False, "imitation": ""}),
    Method("no-vg", TRAINED, "VGPA without vision guidance (ablation)", _VGPA_TRAIN,
           _VGPA_LOAD,
           {"vision_guidance": False, "paes": True, "demo": False, "imitation": ""}),
    Method("no-paes", TRAINED, "VGPA without PAES: plain Gaussian exploration (ablation)",
           _VGPA_TRAIN, _VGPA_LOAD,
           {"vision_guidance": True, "paes": False, "demo": False, "imitation": ""}),
    Method("vgpa-demo", TRAINED, "VGPA plus demonstrations (the oracle's and the scripted "
           "push's) in the low level's batches, with a Q-filtered behaviour-cloning loss "
           "(Nair et al. 2018): a named extension, never `vgpa`", _VGPA_TRAIN, _VGPA_LOAD,
           {"vision_guidance": True, "paes": True, "demo": True, "imitation": ""}),
    Method("vgpa-dagger", TRAINED, "VGPA's high level (DIOL, vision guidance; Algorithm 1) "
           "over a low level learnt by DAgger from the reactive scripted push and swallow "
           "(Ross et al. 2011), the push's sub-goal the grasp's initiation set: a named "
           "extension, never `vgpa`", _VGPA_TRAIN, _VGPA_LOAD,
           {"vision_guidance": True, "paes": True, "demo": False, "imitation": "dagger",
            "low_updates": False, "curriculum": False}),
    Method("vgpa-dagger-ft", TRAINED, "vgpa-dagger whose DAgger low level Algorithm 1 goes "
           "on training by DDPG + HER with the expert's transitions in every batch and a "
           "Q-filtered BC loss (DDPGfD: Vecerik et al. 2017, Nair et al. 2018): a named "
           "extension, never `vgpa`", _VGPA_TRAIN, _VGPA_LOAD,
           {"vision_guidance": True, "paes": True, "demo": False, "imitation": "dagger",
            "low_updates": True, "curriculum": False}),
    Method("hac", TRAINED, "two-level Hierarchical Actor-Critic (Levy et al.)",
           "vgpa_cli.training.hac_loop:train_hac", "vgpa_cli.agents.hac:load_hac_controller",
           _PLAIN),
    Method("flat", TRAINED, "one DDPG+HER policy for the whole harvest",
           "vgpa_cli.training.flat_loop:train_flat", "vgpa_cli.agents.flat:load_flat_controller",
           _PLAIN),
    Method("direct", BASELINE, "scripted direct picking: beneath the target, rise, swallow"),
    Method("scripted-push", BASELINE, "scripted linear push of each ROI obstacle, then the "
           "swallow"),
    Method("oracle", BASELINE, "privileged planner: true state, plans searched in a copy of "
           "the world — the suite's ceiling, never a robot's method", privileged=True),
)}

TRAINED_NAMES = tuple(n for n, m in METHODS.items() if m.kind == TRAINED)
BASELINE_NAMES = tuple(n for n, m in METHODS.items() if m.kind == BASELINE)
PRIVILEGED = frozenset(n for n, m in METHODS.items() if m.privileged)


def method(name: str, kind: str | None = None) -> Method:
    """The record of `name` (of `kind`, if given); one-line error otherwise."""
    m = METHODS.get(name)
    if m is None or (kind is not None and m.kind != kind):
        names = TRAINED_NAMES if kind == TRAINED else BASELINE_NAMES if kind else tuple(METHODS)
        what = {TRAINED: "method", BASELINE: "baseline"}.get(kind or "", "method")
        raise VgpaError(f"unknown {what} '{name}' ({', '.join(names)})")
    return m


def is_privileged(name: str) -> bool:
    """Whether Table I must label `name`'s rows privileged (a variant's name such as
    `oracle[...]` counts as its method)."""
    return name.split("[", 1)[0].split(" ", 1)[0] in PRIVILEGED


def method_of(config: dict[str, Any]) -> str | None:
    """The trained method whose forced switches a config's values match, among those with
    the config's training loop; None when no record fits (used in error messages)."""
    loop = METHODS[config["method"]].train if config.get("method") in METHODS else _VGPA_TRAIN
    for m in METHODS.values():
        if m.kind == TRAINED and m.train == loop and all(
                config.get(k) == v for k, v in m.forces.items()):
            return m.name
    return None


def method_config(name: str, preset: str, **explicit: Any) -> TrainConfig:
    """The resolved `TrainConfig` of a run of method `name`: the preset, then the fields
    given explicitly (a config file's, --seed, --scenarios), then the switches the method
    forces — after refusing any explicit field that contradicts them."""
    from vgpa_cli.training.config import preset_config

    check_consistent(name, explicit)
    return preset_config(preset, **{**explicit, "method": name, **METHODS[name].forces})


def run_settings(name: str, preset: str, config: str | Path | None = None,
                 **overrides: Any) -> tuple[TrainConfig, WorldConfig]:
    """(TrainConfig, WorldConfig) of a new run: `method_config` of the preset, the config
    file's fields and `overrides` (the CLI's --seed, --scenarios), and the file's `[world]`
    table on the default world."""
    from vgpa_cli.training.config import read_config, resolve_world

    file = read_config(config)
    return (method_config(name, preset, **{**file.train, **overrides}),
            resolve_world(file.world))


def check_consistent(name: str, explicit: dict[str, Any]) -> None:
    """Refuse explicitly given TrainConfig fields that contradict method `name`: the run
    would be stored as `name` while training something else."""
    m = method(name, TRAINED)
    if "method" in explicit and explicit["method"] != name:
        raise VgpaError(f"the config says method '{explicit['method']}' but --method is "
                        f"'{name}'")
    clash = {k: v for k, v in explicit.items() if k in m.forces and v != m.forces[k]}
    if clash:
        said = ", ".join(f"{k} = {_toml(v)}" for k, v in sorted(clash.items()))
        really = method_of({**m.forces, **clash, "method": name})
        hint = (f": that is method '{really}' (--method {really})" if really else
                ": no registered method trains that")
        means = ", ".join(f"{k} = {_toml(v)}" for k, v in sorted(m.forces.items()))
        raise VgpaError(f"method '{name}' stands for {means}, but the config sets "
                        f"{said}{hint}")


def run_label(record: Any) -> str:
    """How a trained run's evaluations are named: its method, with `[randomize NAME]` when it
    trained under domain randomisation — another training regime, never pooled with the
    method's plain seeds (Table I and the robustness table key rows by this name; the
    method's record and privilege follow the part before the bracket)."""
    return regime_label(record.method, record.config)


def regime_label(method_name: str, config: dict[str, Any] | None) -> str:
    """`run_label` from a run's method and stored config (for rows read without a record)."""
    shift = (config or {}).get("randomize") or ""
    return f"{method_name}[randomize {Path(shift).stem}]" if shift else method_name


def controller_for_run(record: Any):
    """The evaluation controller of a trained run (a `RunRecord`), by its method's loader."""
    m = METHODS.get(record.method)
    if m is None or m.kind != TRAINED:
        raise VgpaError(f"run {record.id}: no evaluation loader for method '{record.method}'")
    return m.controller(record)


def _resolve(ref: str):
    module, _, name = ref.partition(":")
    return getattr(import_module(module), name)


def _toml(v: Any) -> str:
    return str(v).lower() if isinstance(v, bool) else repr(v)
