"""Settings written before `TrainConfig` had parts: the one place old flat fields are read.

Every run stored before issue 30 (the committed record's among them), the shipped policy's
`config.json` and every config file of that time name their settings flat (`low_net`,
`vg_tau0`, `imitation = "dagger"`, `push_finetune = "ibrl"`, `""` for none). `migrate` maps
such a table to the parts; `new_name` maps one old name (a stored `settings_from` key, say)
to its new dotted name, so `vgpa runs show` of an old run prints today's names.

What the old fields said of a method's identity — `vision_guidance`, `paes`, and `demo` /
`imitation` / `push_finetune` as switches — comes back as `claims`, for the method registry
to hold against the name (`--method vgpa` with `paes = false` is refused, naming `no-paes`).
"""

from __future__ import annotations

from typing import Any

from vgpa_cli.errors import ConfigError

RENAMED = {
    # run
    "scenarios": "run.scenarios", "n_scenarios": "run.n_scenarios",
    "val_scenarios": "run.val_scenarios", "validation_scenes": "run.validation_scenes",
    "observer": "run.observer", "torch_threads": "run.torch_threads",
    "randomize": "run.randomize", "epochs": "run.epochs",
    "episodes_per_epoch": "run.episodes_per_epoch", "max_steps": "run.max_steps",
    # low level
    "low_lr": "low.lr", "low_batch_size": "low.batch_size", "low_buffer_size": "low.buffer_size",
    "low_net": "low.net", "low_gamma": "low.gamma", "low_tau": "low.tau",
    "learning_starts": "low.learning_starts", "update_ratio": "low.update_ratio",
    "n_sampled_goal": "low.n_sampled_goal", "push_cap": "low.push_cap",
    "grasp_cap": "low.grasp_cap", "plain_sigma": "low.gaussian_sigma",
    "low_updates": "low.learns",
    # high level
    "high_lr": "high.lr", "high_batch_size": "high.batch_size",
    "high_buffer_size": "high.buffer_size", "high_net": "high.net",
    "high_gamma": "high.gamma", "high_tau": "high.tau",
    "high_update_ratio": "high.update_ratio", "high_returns": "high.returns",
    "initiation_sets": "high.initiation_sets", "push_initiation": "high.push_initiation",
    "high_margin": "high.margin", "epsilon": "high.epsilon",
    "separate_goal_prob": "high.separate_goal_prob",
    # vision guidance, PAES, the curriculum
    "vg_alpha_max": "vision_guidance.alpha_max", "vg_alpha_min": "vision_guidance.alpha_min",
    "vg_k": "vision_guidance.k", "vg_tau0": "vision_guidance.tau0",
    "vg_lambda": "vision_guidance.lam", "ema_beta": "run.ema_beta",
    "c_alpha": "paes.c_alpha", "c_sigma": "paes.c_sigma", "c_g": "paes.c_g",
    "gamma_min": "paes.gamma_min", "gamma_max": "paes.gamma_max", "kappa": "paes.kappa",
    "mastery": "paes.mastery", "paes_guide": "paes.guide",
    "curriculum": "curriculum.enabled", "curriculum_share": "curriculum.share",
    "curriculum_push": "curriculum.push", "curriculum_midpush": "curriculum.midpush",
    # the low level's start
    "demo_file": "start.demonstrations.file", "demo_batch": "low.demo_batch",
    "teacher": "start.imitation.teacher", "dagger_iterations": "start.imitation.iterations",
    "dagger_trials": "start.imitation.trials", "dagger_epochs": "start.imitation.epochs",
    "dagger_final_epochs": "start.imitation.final_epochs",
    "finetune_trials": "start.finetune.trials", "low_level_from": "start.from_run",
    "critic_pretrain_steps": "start.critic_pretrain_steps",
}
"""Old flat field → its dotted place among the parts."""
SWITCHES = {"demo": "demonstrations", "imitation": "imitation", "push_finetune": "finetune",
            "low_level_from": "from_run"}
"""Old switches (False / "" for off) and the part of `start` each one opened."""
IDENTITY = ("vision_guidance", "paes")
"""Old booleans that only repeated what the method's name says."""
TOP = ("method", "preset", "seed")
EMPTY_IS_NONE = ("val_scenarios", "randomize", "demo_file", "low_level_from")


def is_flat(data: dict[str, Any]) -> bool:
    """Whether a settings table is of the old flat kind (a bare `epochs = 3` counts)."""
    return any(k in RENAMED or k in SWITCHES or k in IDENTITY for k in data) and not any(
        isinstance(data.get(k), dict) for k in ("run", "low", "high", "start"))


def claims_of(stored: dict[str, Any]) -> dict[str, Any]:
    """What a stored config of the old kind said of its method's identity ({} for parts)."""
    return migrate(stored, "stored config")[1] if is_flat(stored) else {}


def new_name(old: str) -> str:
    """The dotted name of an old field (a name that did not change is returned as it is)."""
    if old in SWITCHES:
        return f"start.{SWITCHES[old]}"
    return RENAMED.get(old, old)


def migrate(flat: dict[str, Any], where: str = "config") -> tuple[dict[str, Any], dict[str, Any]]:
    """(the parts, the identity claims) of an old flat table, stored or partial. A part of
    `start` whose switch the table sets off (`imitation = ""`, `demo = false`) is left out
    with its budgets; one whose switch it does not mention keeps the budgets it gives (a
    partial file of `dagger_iterations = 10`, for a method that starts by DAgger)."""
    unknown = sorted(k for k in flat if k not in RENAMED and k not in SWITCHES
                     and k not in IDENTITY and k not in TOP)
    if unknown:
        raise ConfigError(f"{where}: unknown field '{unknown[0]}'")
    claims = {k: flat[k] for k in (*IDENTITY, *SWITCHES) if k in flat}
    off = {part for old, part in SWITCHES.items() if old in flat and not flat[old]}
    out: dict[str, Any] = {k: flat[k] for k in TOP if k in flat}
    start: dict[str, Any] = {}
    for old, value in flat.items():
        if old in IDENTITY or old in TOP or (old in SWITCHES and old != "low_level_from"):
            continue
        if old in EMPTY_IS_NONE and value == "":
            value = None
        path = RENAMED[old].split(".")
        if path[0] == "start":
            if path[1] in off or (path[1] == "critic_pretrain_steps" and not _opens(flat)):
                continue
            node = start
            for p in path[1:-1]:
                node = node.setdefault(p, {})
            node[path[-1]] = value
            continue
        out.setdefault(path[0], {})[path[1]] = value
    for old, part in SWITCHES.items():  # a switch that is on opens its part
        if flat.get(old) and part != "from_run":
            start.setdefault(part, {})
            if old == "push_finetune":
                start[part]["arm"] = flat[old]
    if start and (any(flat.get(s) for s in SWITCHES) or not any(s in flat for s in SWITCHES)):
        out["start"] = start
    return out, claims


def _opens(flat: dict[str, Any]) -> bool:
    """Whether the table opens a start at all (else its start budgets are defaults)."""
    return any(flat.get(s) for s in SWITCHES) or not any(s in flat for s in SWITCHES)
