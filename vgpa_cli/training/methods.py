"""Every method vgpa can train or evaluate, one record each: the method registry.

A method is one packaged file, `vgpa_cli/data/methods/<name>.toml`. Its `[method]` table is
who the method is — whether it is guided by vision and how it explores, how its low level
starts (`start`: `scratch`, `demonstrations`, `imitation`, `imitation+finetune`), what else
its name stands for (`stands_for`: dotted settings a config may not set otherwise), whether
it is privileged; `extends = "other"` takes another method's file under it (then it holds
only what differs). Its `[train]` (parts) and `[world]` tables are the settings its reported
Table I row was trained with. Its code — loop, loader, start, a baseline's factory — is
linked by imports in `methods.registry` (`code`; imported only when used, so the records
read without torch). Baselines are methods too: nothing to train, a factory instead of a
loader.

A run's settings resolve in layers (`resolve_settings`): the plain defaults, the preset, the
method's settings, the `--config` file, the command's flags — so `vgpa train --method M`
alone trains row M, and each setting that differs from the defaults is known with the layer
it came from. A config that contradicts its method (`--method vgpa-dagger` with
`start.finetune.arm = "ibrl"`, or an old file's `paes = false` under `--method vgpa`) is
refused in one line naming the method that config really is, so a stored run's method
always says what it trained (docs/design.md §6).
"""

from __future__ import annotations

import tomllib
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
ORDER = ("vgpa", "no-vg", "no-paes", "vgpa-demo", "vgpa-dagger", "vgpa-ibrl", "vgpa-dagger-ft",
         "hac", "flat", "direct", "scripted-push", "oracle")
"""The methods, in the order tables and help list them (each a packaged file)."""
START_KINDS = ("scratch", "demonstrations", "imitation", "imitation+finetune")
REGISTRY = "vgpa_cli.methods.registry"
"""The module that links every method to its code by imports (`methods.registry`): the
harness sits below the methods, so it reaches the table by this one name, on first use."""


def code(name: str):
    """Method `name`'s code (`methods.registry.MethodCode`)."""
    return import_module(REGISTRY).CODE[name]


@dataclass(frozen=True)
class Method:
    name: str
    kind: str
    """`trained` (vgpa train --method) or `baseline` (vgpa eval --baseline)."""
    summary: str
    vision_guidance: bool = False
    """D of each epoch's episodes take their options from perception (Eq. 3)."""
    exploration: str = "gaussian"
    """`paes` (Eqs. 4–6) or `gaussian` (the policy plus N(0, low.gaussian_sigma²))."""
    start: str = "scratch"
    """How its low level starts (`START_KINDS`)."""
    stands_for: dict[str, Any] = field(default_factory=dict)
    """Dotted settings its name fixes (`start.imitation.teacher`, `low.learns`, …)."""
    privileged: bool = False
    """Sees what a robot cannot (Table I labels its rows so)."""
    train: dict[str, Any] = field(default_factory=dict)
    """Its own settings (parts), layered on the preset."""
    world: dict[str, Any] = field(default_factory=dict)
    """Its own world settings."""

    def train_function(self):
        if self.kind != TRAINED:
            raise VgpaError(f"'{self.name}' is a baseline: nothing to train "
                            f"(vgpa eval --baseline {self.name})")
        return code(self.name).loop

    def low_level_start(self):
        """The method's `LowLevelStart` (None: its loop's own start)."""
        return code(self.name).start

    def controller(self, record: Any = None):
        """A fresh evaluation controller: a baseline's, or a trained run's (`record`)."""
        if self.kind == BASELINE:
            return code(self.name).factory(self.name)
        return code(self.name).loader(record)

    @property
    def label(self) -> str:
        """The name as Table I shows it."""
        return f"{self.name} (privileged)" if self.privileged else self.name

    @property
    def paes(self) -> bool:
        return self.exploration == "paes"


def method_path(name: str) -> Path:
    """The packaged file of method `name`."""
    return Path(str(resources.files("vgpa_cli"))) / "data" / "methods" / f"{name}.toml"


def _document(name: str, seen: tuple[str, ...] = ()) -> dict[str, Any]:
    """Method `name`'s packaged document with what it `extends` under it: the parent's
    `[method]` fields (but its summary), `stands_for`, `[train]` and `[world]`, the child's
    on top, part by part."""
    if name in seen:
        raise VgpaError(f"method files extend in a circle: {' → '.join((*seen, name))}")
    doc = tomllib.loads(method_path(name).read_text(encoding="utf-8"))
    parent = doc.get("method", {}).pop("extends", None)
    if parent is None:
        return doc
    base = _document(parent, (*seen, name))
    base.get("method", {}).pop("summary", None)
    return _merge(base, doc)


def _merge(base: dict[str, Any], top: dict[str, Any]) -> dict[str, Any]:
    out = dict(base)
    for k, v in top.items():
        out[k] = _merge(out[k], v) if isinstance(v, dict) and isinstance(out.get(k), dict) else v
    return out


def _read(name: str) -> Method:
    doc = _document(name)
    head = dict(doc.get("method", {}))
    return Method(name=name, train=doc.get("train", {}), world=doc.get("world", {}), **head)


METHODS: dict[str, Method] = {name: _read(name) for name in ORDER}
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


# ---------------------------------------------------------------------------- what a name stands for
def start_kind(cfg: TrainConfig) -> str:
    """How a config's low level starts, as a method's `start` names it."""
    s = cfg.start
    parts = [] if s is None else [p for p in ("demonstrations", "imitation", "finetune")
                                  if getattr(s, p) is not None]
    return "+".join(parts) or "scratch"


def setting(cfg: TrainConfig, dotted: str) -> Any:
    """A config's setting by its dotted name (None where a part of `start` is absent)."""
    value: Any = cfg
    for name in dotted.split("."):
        value = getattr(value, name, None) if value is not None else None
    return value


def identity(m: Method, cfg: TrainConfig) -> dict[str, Any]:
    """What of `cfg` method `m`'s name stands for, as `cfg` has it."""
    return {"start": start_kind(cfg), **{k: setting(cfg, k) for k in m.stands_for}}


def method_of(cfg: TrainConfig, claims: dict[str, Any] | None = None) -> str | None:
    """The trained method, of `cfg`'s loop, whose name stands for what `cfg` (and an old
    file's identity `claims`: `vision_guidance`, `paes`) is; None when none does."""
    claims = claims or {}
    loop = code(cfg.method).loop if cfg.method in METHODS else None
    for m in METHODS.values():
        if (m.kind == TRAINED and code(m.name).loop is loop
                and all(_same(identity(m, cfg)[k], v) for k, v in _stands(m).items())
                and claims.get("vision_guidance", m.vision_guidance) == m.vision_guidance
                and claims.get("paes", m.paes) == m.paes):
            return m.name
    return None


def _stands(m: Method) -> dict[str, Any]:
    return {"start": m.start, **m.stands_for}


def check_consistent(cfg: TrainConfig, claims: dict[str, Any] | None = None) -> None:
    """Refuse a resolved config that contradicts its method: the run would be stored as
    `cfg.method` while training something else. What a file cannot say — that its start's
    kind, its `stands_for` settings and an old file's identity claims are the name's."""
    m = method(cfg.method, TRAINED)
    claims = claims or {}
    have = identity(m, cfg)
    clash = {k: have[k] for k, v in _stands(m).items() if not _same(have[k], v)}
    clash |= {k: v for k, v in claims.items()
              if k in ("vision_guidance", "paes") and v != getattr(m, k)}
    if not clash:
        return
    said = ", ".join(f"{k} = {_toml(v)}" for k, v in sorted(clash.items()))
    really = method_of(cfg, claims)
    hint = (f": that is method '{really}' (--method {really})" if really else
            ": no registered method trains that")
    means = ", ".join(f"{k} = {_toml(v)}" for k, v in sorted(
        {**_stands(m), "vision_guidance": m.vision_guidance, "paes": m.paes}.items()))
    raise VgpaError(f"method '{m.name}' stands for {means}, but the config has {said}{hint}")


# ---------------------------------------------------------------------------- settings in layers
@dataclass(frozen=True)
class RunSettings:
    """A new run's resolved settings and where each one that is not a plain default came
    from."""

    train: TrainConfig
    world: WorldConfig
    sources: dict[str, str]
    """Setting → layer (`LAYERS`) for every TrainConfig setting (dotted: `low.net`, but not
    `method` and `preset`) and world field (`world.task.push_goal`) whose value differs from
    the plain defaults: the last layer that changed it."""


def resolve_settings(name: str, preset: str, config: str | Path | ConfigFile | None = None,
                     **flags: Any) -> RunSettings:
    """The settings of a new run of method `name` (module doc): the plain defaults, then
    preset `preset`, the method's own settings, the config file (a path, inline JSON or a
    read `ConfigFile`), `flags` (the command's --seed, --scenarios as `run.scenarios`); then
    refuse a result that contradicts the method. A layer that restates the value below it
    does not become its source, so a config file repeating the method's settings resolves,
    and reports, exactly as the bare method. A preset's budgets of a part of `start` apply
    where the method's start has that part."""
    from vgpa_cli.config import WorldConfig, flatten, unflatten
    from vgpa_cli.training.config import (
        ConfigFile,
        TrainConfig,
        preset_config,
        preset_overrides,
        read_config,
        resolve_world,
    )

    m = method(name, TRAINED)
    file = config if isinstance(config, ConfigFile) else read_config(config)
    if "method" in file.train and file.train["method"] != name:
        raise VgpaError(f"the config says method '{file.train['method']}' but --method is "
                        f"'{name}'")
    budgets = preset_overrides(preset)
    start_budgets = _flat({"start": budgets.pop("start", {})})
    layers = [("preset", {**_flat(budgets), "preset": preset}), ("method", _flat(m.train)),
              ("file", _flat(file.train)), ("flag", _flat(unflatten(flags)))]
    owned = {k.split(".")[1] for _, fields in layers for k in fields if k.startswith("start.")}
    layers[0][1].update({k: v for k, v in start_budgets.items() if owned and k != "start" and (
        len(k.split(".")) < 3 or k.split(".")[1] in owned)})
    base = flatten({k: v for k, v in TrainConfig().to_dict().items() if k != "start"})
    train, sources = _layered(base, layers + [("method", {"method": name})])
    world, world_sources = _layered(flatten(WorldConfig().to_dict()), [
        ("method", flatten(m.world)), ("file", flatten(file.world))])
    nested = unflatten({k: v for k, v in train.items() if k != "preset"})
    cfg = preset_config(preset, **nested)
    check_consistent(cfg, file.claims)
    resolved_world = resolve_world(unflatten({k: world[k] for k in world_sources}))
    sources.pop("method", None)
    sources.pop("preset", None)
    sources = {k: v for k, v in sources.items() if train.get(k) != {}}  # a part's presence
    # is what the method's name stands for (`start`), not a setting of its own
    return RunSettings(cfg, resolved_world,
                       {**sources, **{f"world.{k}": v for k, v in world_sources.items()}})


def method_config(name: str, preset: str, **explicit: Any) -> TrainConfig:
    """The resolved `TrainConfig` of a run of method `name` with `explicit` settings (parts
    as dicts, `seed`) on its own (`resolve_settings`)."""
    from vgpa_cli.training.config import ConfigFile

    return resolve_settings(name, preset, ConfigFile(train=explicit)).train


def run_settings(name: str, preset: str, config: str | Path | None = None,
                 **overrides: Any) -> tuple[TrainConfig, WorldConfig]:
    """(TrainConfig, WorldConfig) of a new run: `resolve_settings` of the config file and
    `overrides` (the CLI's --seed, and `run.scenarios` for --scenarios)."""
    s = resolve_settings(name, preset, config, **overrides)
    return s.train, s.world


def differences(config: dict[str, Any], world: dict[str, Any] | None,
                sources: dict[str, str] | None = None) -> list[tuple[str, Any, str]]:
    """(setting, value, source) of every setting of a (stored) config and world that differs
    from the plain defaults, in field order, by today's dotted names (a run stored before the
    parts is read through `training.migrate`); the source from `sources` ("–": not
    recorded)."""
    from vgpa_cli.config import WorldConfig, flatten
    from vgpa_cli.training.config import TrainConfig, config_from_dict
    from vgpa_cli.training.migrate import new_name

    sources = {new_name(k) if not k.startswith("world.") else k: v
               for k, v in (sources or {}).items()}
    rows = []
    values = flatten(config_from_dict(config).to_dict())
    plain = flatten(TrainConfig().to_dict())
    for prefix, have, default in (("", values, plain),
                                  ("world.", flatten(world or {}),
                                   flatten(WorldConfig().to_dict()))):
        for k in [*(k for k in default if k in have), *(k for k in have if k not in default)]:
            if (k in ("method", "preset") and not prefix) or (
                    k in default and _same(have[k], default[k])):
                continue
            rows.append((prefix + k, have[k], sources.get(prefix + k, "–")))
    return rows


def _flat(d: dict[str, Any], prefix: str = "") -> dict[str, Any]:
    """`config.flatten`, keeping an empty table as a value: `[start.demonstrations]` with no
    fields still says the part is there."""
    out: dict[str, Any] = {}
    for k, v in d.items():
        if isinstance(v, dict) and v:
            out.update(_flat(v, f"{prefix}{k}."))
        else:
            out[prefix + k] = v
    return out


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


# ---------------------------------------------------------------------------- runs
def run_label(record: Any) -> str:
    """How a trained run's evaluations are named: its method, with `[randomize NAME]` when it
    trained under domain randomisation (`db.records.regime_label`)."""
    return regime_label(record.method, record.config)


def load_shipped(folder: Path | None = None):
    """The policy shipped with the package (`methods.registry.SHIPPED`)."""
    return import_module(REGISTRY).SHIPPED(folder)


def controller_for_run(record: Any):
    """The evaluation controller of a trained run (a `RunRecord`), by its method's loader."""
    m = METHODS.get(record.method)
    if m is None or m.kind != TRAINED:
        raise VgpaError(f"run {record.id}: no evaluation loader for method '{record.method}'")
    return m.controller(record)


def _toml(v: Any) -> str:
    return str(v).lower() if isinstance(v, bool) else repr(v)
