"""Every method vgpa can train or evaluate, one record each: the method registry.

A `Method` is the whole identity of a Table I row's method: how it trains (its loop, a
`training.contract.TrainFunction`), how a trained run becomes an evaluation controller (its
loader), the config switches the name stands for (`forces`), and whether it is privileged
(it sees what a robot cannot: the `oracle`'s true state and planning in a copy of the
world). Baselines are methods too: nothing to train, a factory instead of a loader.

A method also carries its own settings (`settings`): the TrainConfig and WorldConfig fields
its reported Table I row was trained with, a packaged file `vgpa_cli/data/methods/<name>.toml`
in `--config`'s format. A run's settings are resolved in layers (`resolve_settings`): the
plain defaults, the preset, the method's settings, the `--config` file, the command's flags,
and last the switches the name stands for — so `vgpa train --method M` alone trains row M, and
each setting that differs from the defaults is known with the layer it came from.

A config that contradicts its method — `--method vgpa` with `paes = false` — is refused
(`method_config`, one line naming the method that config really is), so a stored run's
`method` always says what it trained (DESIGN §6). Code is referred to by dotted name and
imported only when used, so the registry can be read (CLI choices, Table I labels) without
loading torch, and a baseline added to `teachers.baselines.BASELINES` needs only its record here.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from importlib import import_module, resources
from pathlib import Path
from typing import TYPE_CHECKING, Any

from vgpa_cli.db.records import regime_label
from vgpa_cli.errors import VgpaError

if TYPE_CHECKING:
    from vgpa_cli.config import WorldConfig
    from vgpa_cli.training.config import ConfigFile, TrainConfig

TRAINED, BASELINE = "trained", "baseline"
LAYERS = ("preset", "method", "file", "flag")
"""Where a run's setting can come from, lowest first (`resolve_settings`)."""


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
    settings: str = ""
    """Its own settings: the stem of `vgpa_cli/data/methods/<settings>.toml`, the fields its
    reported row was trained with (budgets stay the preset's); empty: the plain defaults."""
    start: str = ""
    """Dotted `module:object` of how its low level starts, when not from scratch (a
    `training.contract.LowLevelStart`, handed to its loop)."""

    def low_level_start(self):
        """The method's `LowLevelStart` (None: its loop's own start)."""
        return _resolve(self.start) if self.start else None

    def own_settings(self) -> ConfigFile:
        """The method's settings file, read as a `--config` file is (empty: none)."""
        from vgpa_cli.training.config import ConfigFile, read_config

        if not self.settings:
            return ConfigFile()
        return read_config(settings_path(self.settings))

    def train_function(self):
        if self.kind != TRAINED:
            raise VgpaError(f"'{self.name}' is a baseline: nothing to train "
                            f"(vgpa eval --baseline {self.name})")
        return _resolve(self.train)

    def controller(self, record: Any = None):
        """A fresh evaluation controller: a baseline's, or a trained run's (`record`)."""
        if self.kind == BASELINE:
            return _resolve("vgpa_cli.teachers.baselines:make_baseline")(self.name)
        return _resolve(self.loader)(record)

    @property
    def label(self) -> str:
        """The name as Table I shows it."""
        return f"{self.name} (privileged)" if self.privileged else self.name


_VGPA_TRAIN = "vgpa_cli.methods.vgpa.algorithm1:train_vgpa"
_IMITATION = "vgpa_cli.methods.imitation.start:START"
PRETRAINED = "vgpa_cli.methods.vgpa.pretrained:load_pretrained"
"""The shipped policy's loader (`vgpa eval --pretrained`)."""
_VGPA_LOAD = "vgpa_cli.methods.vgpa.loaders:load_vgpa_controller"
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
           {"vision_guidance": True, "paes": True, "demo": True, "imitation": ""},
           start=_IMITATION),
    Method("vgpa-dagger", TRAINED, "VGPA's high level (DIOL, vision guidance; Algorithm 1) "
           "over a low level learnt by DAgger from the reactive scripted push and swallow "
           "(Ross et al. 2011), the push's sub-goal the grasp's initiation set: a named "
           "extension, never `vgpa`", _VGPA_TRAIN, _VGPA_LOAD,
           {"vision_guidance": True, "paes": True, "demo": False, "imitation": "dagger",
            "low_updates": False, "curriculum": False, "teacher": "scripted",
            "push_finetune": ""}, settings="vgpa-dagger", start=_IMITATION),
    Method("vgpa-ibrl", TRAINED, "vgpa-dagger whose DAgger push is fine-tuned by reward "
           "before the grasp learns after it, IBRL-style (Hu et al. 2024: the frozen "
           "imitation actor and the RL actor both propose, the critic picks, in acting and "
           "in the target; the actor anchored to its start), the RL actor kept: a named "
           "extension, never `vgpa`", _VGPA_TRAIN, _VGPA_LOAD,
           {"vision_guidance": True, "paes": True, "demo": False, "imitation": "dagger",
            "low_updates": False, "curriculum": False, "teacher": "scripted",
            "push_finetune": "ibrl"}, settings="vgpa-dagger", start=_IMITATION),
    Method("vgpa-dagger-ft", TRAINED, "vgpa-dagger whose DAgger low level Algorithm 1 goes "
           "on training by DDPG + HER with the expert's transitions in every batch and a "
           "Q-filtered BC loss (DDPGfD: Vecerik et al. 2017, Nair et al. 2018): a named "
           "extension, never `vgpa`", _VGPA_TRAIN, _VGPA_LOAD,
           {"vision_guidance": True, "paes": True, "demo": False, "imitation": "dagger",
            "low_updates": True, "curriculum": False, "teacher": "scripted",
            "push_finetune": ""}, settings="vgpa-dagger", start=_IMITATION),
    Method("hac", TRAINED, "two-level Hierarchical Actor-Critic (Levy et al.)",
           "vgpa_cli.methods.hac.loop:train_hac", "vgpa_cli.methods.hac.agent:load_hac_controller",
           _PLAIN),
    Method("flat", TRAINED, "one DDPG+HER policy for the whole harvest",
           "vgpa_cli.methods.flat.loop:train_flat", "vgpa_cli.methods.flat.agent:load_flat_controller",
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


def settings_path(stem: str) -> Path:
    """The packaged settings file `stem` (`Method.settings`)."""
    return Path(str(resources.files("vgpa_cli"))) / "data" / "methods" / f"{stem}.toml"


@dataclass(frozen=True)
class RunSettings:
    """A new run's resolved settings and where each one that is not a plain default came
    from."""

    train: TrainConfig
    world: WorldConfig
    sources: dict[str, str]
    """Setting → layer (`LAYERS`) for every TrainConfig field (but `method` and `preset`)
    and every world field (`world.task.push_goal`) whose value differs from the plain
    defaults: the last layer that changed it."""


def resolve_settings(name: str, preset: str, config: str | Path | ConfigFile | None = None,
                     **flags: Any) -> RunSettings:
    """The settings of a new run of method `name` (module doc): the plain defaults, then
    preset `preset`, the method's own settings, the config file (a path, inline JSON or a
    read `ConfigFile`), `flags` (the command's --seed, --scenarios), and last the switches
    the method forces — after refusing any given field that contradicts them. A layer that
    restates the value below it does not become its source, so a config file repeating the
    method's settings resolves, and reports, exactly as the bare method."""
    from vgpa_cli.config import WorldConfig, flatten, unflatten
    from vgpa_cli.training.config import (
        PRESETS, ConfigFile, TrainConfig, preset_config, read_config, resolve_world,
    )

    m = method(name, TRAINED)
    if preset not in PRESETS:
        preset_config(preset)  # the one-line error naming the presets
    file = config if isinstance(config, ConfigFile) else read_config(config)
    own = m.own_settings()
    check_consistent(name, {**own.train, **file.train, **flags})
    train, sources = _layered(flatten(TrainConfig().to_dict()), [
        ("preset", {**PRESETS[preset], "preset": preset}), ("method", own.train),
        ("file", file.train), ("flag", flags), ("method", {"method": name, **m.forces})])
    world, world_sources = _layered(flatten(WorldConfig().to_dict()), [
        ("method", flatten(own.world)), ("file", flatten(file.world))])
    cfg = preset_config(preset, **{k: v for k, v in train.items() if k != "preset"})
    resolved_world = resolve_world(unflatten({k: world[k] for k in world_sources}))
    sources.pop("method", None)
    sources.pop("preset", None)
    return RunSettings(cfg, resolved_world,
                       {**sources, **{f"world.{k}": v for k, v in world_sources.items()}})


def method_config(name: str, preset: str, **explicit: Any) -> TrainConfig:
    """The resolved `TrainConfig` of a run of method `name` with `explicit` fields (a config
    file's, --seed, --scenarios) on its settings (`resolve_settings`)."""
    from vgpa_cli.training.config import ConfigFile

    return resolve_settings(name, preset, ConfigFile(train=explicit)).train


def run_settings(name: str, preset: str, config: str | Path | None = None,
                 **overrides: Any) -> tuple[TrainConfig, WorldConfig]:
    """(TrainConfig, WorldConfig) of a new run: `resolve_settings` of the config file's
    fields and `overrides` (the CLI's --seed, --scenarios)."""
    s = resolve_settings(name, preset, config, **overrides)
    return s.train, s.world


def differences(config: dict[str, Any], world: dict[str, Any] | None,
                sources: dict[str, str] | None = None) -> list[tuple[str, Any, str]]:
    """(setting, value, source) of every setting of a (stored) config and world that differs
    from the plain defaults, in field order; the source from `sources` ("–": not recorded,
    a run stored before its sources were)."""
    from vgpa_cli.config import WorldConfig, flatten
    from vgpa_cli.training.config import TrainConfig

    sources = sources or {}
    rows = []
    for prefix, values, plain in (("", config, TrainConfig().to_dict()),
                                  ("world.", world or {}, WorldConfig().to_dict())):
        values, plain = flatten(values), flatten(plain)
        for k in [*(k for k in plain if k in values), *(k for k in values if k not in plain)]:
            if (k in ("method", "preset") and not prefix) or (
                    k in plain and _same(values[k], plain[k])):
                continue
            rows.append((prefix + k, values[k], sources.get(prefix + k, "–")))
    return rows


def _layered(base: dict[str, Any], layers: list[tuple[str, dict[str, Any]]]
             ) -> tuple[dict[str, Any], dict[str, str]]:
    """`base` with each layer's values on top, and for every value that ends up differing
    from `base` the last layer that changed it."""
    values, sources = dict(base), {}
    for layer, fields in layers:
        for k, v in fields.items():
            if k not in values or not _same(v, values[k]):
                values[k], sources[k] = v, layer
    return values, {k: s for k, s in sources.items()
                    if k not in base or not _same(values[k], base[k])}


def _same(a: Any, b: Any) -> bool:
    """Equal as data (a TOML list equals a tuple default)."""
    def plain(v):
        return [plain(x) for x in v] if isinstance(v, (list, tuple)) else v
    return plain(a) == plain(b)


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


def load_shipped(folder: Path | None = None):
    """The policy shipped with the package (`methods.vgpa.pretrained.load_pretrained`)."""
    return _resolve(PRETRAINED)(folder)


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
