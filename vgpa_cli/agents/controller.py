"""The trained VGPA hierarchy as an evaluation `Controller` (and the epoch's validation).

Greedy all the way: the high level asks g^H = (0, 1) (harvest) and takes argmax Q; the
option's own low-level actor (π_push or π_grasp) acts deterministically. An option ends when
its sub-goal is reached *as perceived* (`env.perceived_reached()`: Eqs. 8–10 on the perceived
achieved goal) or after its step cap, and the high level then chooses again. Every decision
reads only the perceived observation and the env's perception hooks, never `env.world_state`
or the true achieved goal; each option's record also notes whether the true world agreed at
its end (`achieved`) — bookkeeping for validation and diagnosis, never an input.

For diagnosis, `schedule` takes the options from elsewhere with the same low level:
`vision` (the vision-guided option of Eq. 3's module — push while the perceived ROI holds an
obstacle) or `grasp` (grasp only: learnt direct picking). That separates what the high level
costs from what the low level can do.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from vgpa_cli.agents.diol import DIOL
from vgpa_cli.agents.low_level import HIGH_OBS_DIM, current_obs, high_level_obs, scale_obs
from vgpa_cli.agents.paes import PaesDDPG
from vgpa_cli.agents.sb3_adapter import MODEL_FILE, load_actor
from vgpa_cli.envs import rewards as R
from vgpa_cli.envs.harvest_env import available_options
from vgpa_cli.errors import VgpaError

HARVEST_GOAL = np.array([0.0, 1.0], dtype=np.float32)
SEPARATE_GOAL = np.array([1.0, 0.0], dtype=np.float32)
SCHEDULES = ("policy", "vision", "grasp")


@dataclass
class OptionRecord:
    option: int
    source: str
    steps: int = 0
    reached: bool = False
    """The perceived sub-goal test held (what ended the option)."""
    achieved: bool = False
    """The sub-goal held in the true world when the option ended (measured, not acted on)."""


@dataclass
class HierarchicalController:
    """`Controller` protocol of `vgpa_cli.evaluation.protocol`: begin_trial / act."""

    high: DIOL
    actors: dict[int, Callable[[dict[str, np.ndarray]], np.ndarray]]
    """Per option: its deterministic low-level action in [−1, 1] for one observation
    (leading axis 1)."""
    caps: dict[int, int]
    name: str = "vgpa"
    schedule: str = "policy"
    """Where options come from: `policy` (π^H, the method itself), `vision`, `grasp`."""
    goal: np.ndarray = field(default_factory=lambda: HARVEST_GOAL.copy())
    initiation_sets: bool = False
    """π^H chooses among the options whose initiation set holds the state
    (`envs.harvest_env.available_options`, `TrainConfig.initiation_sets`)."""
    push_open: str = "way"
    """Where the push's initiation set holds (`TrainConfig.push_initiation`)."""
    options: list[OptionRecord] = field(default_factory=list)

    def __post_init__(self) -> None:
        if self.schedule not in SCHEDULES:
            raise ValueError(f"unknown schedule '{self.schedule}' ({', '.join(SCHEDULES)})")

    def begin_trial(self, env) -> None:
        self.options = []

    def act(self, env, obs: dict[str, np.ndarray]) -> np.ndarray:
        cur = self.options[-1] if self.options else None
        if cur is not None:
            cur.reached = env.perceived_reached()
        if cur is None or cur.reached or cur.steps >= self.caps[cur.option]:
            if cur is not None:
                cur.achieved = _true_reached(env, obs)
            option = self.choose(env, obs)
            env.set_option(option)
            obs = current_obs(env)
            cur = OptionRecord(option, self.schedule)
            self.options.append(cur)
        cur.steps += 1
        return self.actors[cur.option]({k: v[None] for k, v in scale_obs(obs).items()})

    def choose(self, env, obs: dict[str, np.ndarray]) -> int:
        if self.schedule == "vision":
            return int(env.vision_guided_option())
        if self.schedule == "grasp":
            return R.GRASP
        avail = (available_options(obs["observation"], env.cfg.task, self.push_open)
                 if self.initiation_sets else None)
        return self.high.greedy(high_level_obs(scale_obs(obs)["observation"]), self.goal, avail)

    def end_trial(self, info: dict) -> None:
        """Close the last option with the trial's final step (the protocol has no such call;
        validation uses it to count the last option's sub-goal)."""
        if self.options:
            self.options[-1].reached = bool(info.get("perceived_success"))
            self.options[-1].achieved = bool(info.get("is_success"))


def _true_reached(env, obs: dict[str, np.ndarray]) -> bool:
    """The current option's sub-goal in the true world (measurement only)."""
    return float(env.compute_reward(obs["achieved_goal"], obs["desired_goal"], {})) == 0.0


def run_greedy_trial(env, controller: HierarchicalController, scenario, seed: int) -> dict:
    """One greedy trial on the harvest env `env`: what validation measures per scene."""
    obs, info = env.reset(seed=seed, options={"scenario": scenario})
    controller.begin_trial(env)
    steps = 0
    while True:
        obs, _, term, trunc, info = env.step(controller.act(env, obs))
        steps += 1
        if term or trunc:
            break
    controller.end_trial(info)
    opts = controller.options
    return {"success": int(bool(info["harvest_success"])), "steps": steps,
            "failure_reason": info["failure_reason"], "n_options": len(opts),
            "options_achieved": sum(o.achieved for o in opts), "options": opts,
            "pushes": sum(o.option == R.PUSH for o in opts)}


LOW_FOLDERS = {R.PUSH: "low_push", R.GRASP: "low_grasp"}
"""Where a checkpoint keeps each option's low-level policy (`sb3_adapter.save_model` files)."""


def load_vgpa_controller(record: Any) -> HierarchicalController:
    """The greedy VGPA hierarchy of a run's last epoch-end checkpoint (also its no-vg /
    no-paes ablations), for `vgpa eval --run RUN_ID`: both actors and DIOL's nets, no replay
    data, no env of its own."""
    return load_hierarchy(Path(record.run_dir) / "checkpoint", record.config, record.method,
                          f"run {record.id}")


def load_greedy_diol(folder: Path, cfg: dict) -> DIOL:
    """π^H's option-value nets saved in `folder` (`diol.pt`, full or policy-only), without
    its replay buffer: for acting, exporting or shipping."""
    high = DIOL(HIGH_OBS_DIM, hidden=tuple(cfg["high_net"]), gamma=cfg["high_gamma"],
                buffer_size=1)
    high.load(Path(folder), with_buffer=False)
    return high


def load_hierarchy(folder: Path, cfg: dict, name: str, what: str) -> HierarchicalController:
    """The greedy hierarchy saved in `folder` (a checkpoint, or shipped weights) with its
    config `cfg`."""
    paths = {o: Path(folder) / sub / MODEL_FILE for o, sub in LOW_FOLDERS.items()}
    missing = [str(p) for p in paths.values() if not p.is_file()]
    if missing:
        raise VgpaError(f"{what} has no trained policy in {folder} (missing {missing[0]}: no "
                        "epoch finished, or a run of an older layout)")
    actors = {o: load_actor(PaesDDPG, p).actor_action  # type: ignore[attr-defined]
              for o, p in paths.items()}
    high = load_greedy_diol(folder, cfg)
    caps = {R.PUSH: int(cfg["push_cap"]), R.GRASP: int(cfg["grasp_cap"])}
    return HierarchicalController(high=high, actors=actors, caps=caps, name=name,
                                  initiation_sets=bool(cfg.get("initiation_sets", False)),
                                  push_open=str(cfg.get("push_initiation", "way")))
