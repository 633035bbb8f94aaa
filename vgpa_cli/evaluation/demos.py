"""Demonstration data from the oracle and the scripted controllers (`vgpa demos`).

Each recorded step holds the observation as the policy sees it — the env's observation for
the option the step plays, after the controller labelled it (`env.set_option`), through the
observer chosen (`noisy` by default: what training sees) — the action, the option label,
whether the step reached that option's sub-goal (the env's Eqs. 8–10 reward is 0 after it),
whether its option segment did, and the trial's outcome. Trials are run by the evaluation
protocol (`run_trial`, the protocol's trial seeds), so a demonstration is the same trial Table I
counts. Only training scenes are recorded: demonstrations feed learning.

The file is one `.npz`: per-step arrays `observation`, `achieved_goal`, `desired_goal`,
`action`, `next_observation`, `next_achieved_goal` (after the step, for the step's option: a
transition a learner can replay), `option`, `step_reached`, `option_reached`, `trial` (an
index into the per-trial arrays `trial_controller`, `trial_scenario`, `trial_k`, `trial_success`, `trial_failure`), and
`meta` (JSON text: suite, perception, trials, the observation layout).
"""

from __future__ import annotations

import json
from collections.abc import Callable, Sequence
from pathlib import Path
from typing import Any

import numpy as np

from vgpa_cli.teachers.baselines import make_baseline
from vgpa_cli.errors import VgpaError
from vgpa_cli.evaluation.protocol import run_trial
from vgpa_cli.scenarios.model import Scenario
from vgpa_cli.suites import refuse_held_out

DEMO_CONTROLLERS = ("oracle", "scripted-push", "direct")
ARRAYS = ("observation", "achieved_goal", "desired_goal", "action", "next_observation",
          "next_achieved_goal")


class _Recorder:
    """Wraps a controller: records what the policy would see for each action it takes."""

    def __init__(self, inner) -> None:
        self.inner = inner
        self.name = inner.name
        self.steps: list[dict[str, Any]] = []
        self.env = None

    def begin_trial(self, env) -> None:
        self.env = env
        self.steps = []
        self.inner.begin_trial(env)

    @property
    def search_time(self) -> float:
        return float(getattr(self.inner, "search_time", 0.0))

    def act(self, env, obs) -> np.ndarray:
        a = np.asarray(self.inner.act(env, obs), dtype=np.float32)
        seen = env._obs()  # noqa: SLF001 - the observation for the option just labelled
        self.steps.append({"observation": seen["observation"],
                           "achieved_goal": seen["achieved_goal"],
                           "desired_goal": seen["desired_goal"], "action": a,
                           "option": int(env.option), "reached": False})
        return a

    def after_step(self, k: int) -> None:
        """After step k (k ≥ 1): did it reach the sub-goal of the option it played?"""
        if k == 0 or not self.steps:
            return
        now = self.env._obs()  # noqa: SLF001
        step = self.steps[-1]
        step["next_observation"] = now["observation"]
        step["next_achieved_goal"] = now["achieved_goal"]
        if self.env.option == step["option"]:
            r = float(self.env.compute_reward(now["achieved_goal"], now["desired_goal"], {}))
            step["reached"] = r == 0.0


def _segments_reached(options: list[int], reached: list[bool]) -> list[bool]:
    """Each step's option segment (a maximal run of one option) reached its sub-goal."""
    out = [False] * len(options)
    i = 0
    while i < len(options):
        j = i
        while j < len(options) and options[j] == options[i]:
            j += 1
        hit = any(reached[i:j])
        out[i:j] = [hit] * (j - i)
        i = j
    return out


def record_demos(scenarios: Sequence[Scenario], controllers: Sequence[str], trials: int,
                 env, on_trial: Callable[[str, Any], None] | None = None) -> dict[str, np.ndarray]:
    """Run every controller on every scene × trial in `env`; the arrays of the file."""
    refuse_held_out(scenarios, "demonstrations")
    for name in controllers:
        if name not in DEMO_CONTROLLERS:
            raise VgpaError(f"unknown demonstrator '{name}' ({', '.join(DEMO_CONTROLLERS)})")
    steps: dict[str, list] = {k: [] for k in (*ARRAYS, "option", "step_reached",
                                              "option_reached", "trial")}
    per_trial: dict[str, list] = {k: [] for k in ("controller", "scenario", "k", "success",
                                                  "failure")}
    for name in controllers:
        rec = _Recorder(make_baseline(name))
        for s in scenarios:
            for k in range(trials):
                result = run_trial(env, rec, s, k, on_step=rec.after_step)
                t = len(per_trial["k"])
                options = [st["option"] for st in rec.steps]
                reached = [st["reached"] for st in rec.steps]
                for st, seg in zip(rec.steps, _segments_reached(options, reached)):
                    for key in ARRAYS:
                        steps[key].append(st[key])
                    steps["option"].append(st["option"])
                    steps["step_reached"].append(st["reached"])
                    steps["option_reached"].append(seg)
                    steps["trial"].append(t)
                per_trial["controller"].append(name)
                per_trial["scenario"].append(s.id)
                per_trial["k"].append(k)
                per_trial["success"].append(result.success)
                per_trial["failure"].append(result.failure_reason or "")
                if on_trial is not None:
                    on_trial(name, result)
        close = getattr(rec.inner, "close", None)
        if close is not None:
            close()
    out = {k: np.asarray(steps[k], dtype=np.float32) for k in ARRAYS}
    out["option"] = np.asarray(steps["option"], dtype=np.int8)
    out["step_reached"] = np.asarray(steps["step_reached"], dtype=bool)
    out["option_reached"] = np.asarray(steps["option_reached"], dtype=bool)
    out["trial"] = np.asarray(steps["trial"], dtype=np.int32)
    out["trial_controller"] = np.asarray(per_trial["controller"])
    out["trial_scenario"] = np.asarray(per_trial["scenario"])
    out["trial_k"] = np.asarray(per_trial["k"], dtype=np.int32)
    out["trial_success"] = np.asarray(per_trial["success"], dtype=bool)
    out["trial_failure"] = np.asarray(per_trial["failure"])
    return out


def write_demos(arrays: dict[str, np.ndarray], path: Path, meta: dict[str, Any]) -> Path:
    """Write the `.npz` atomically (a killed run leaves no half file)."""
    from vgpa_cli.policy.observation import OBS_LAYOUT

    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    layout = {k: [v.start, v.stop] for k, v in OBS_LAYOUT.items()}
    tmp = path.with_name(path.name + ".tmp.npz")
    np.savez_compressed(tmp, meta=np.asarray(json.dumps({**meta, "obs_layout": layout})),
                        **arrays)
    tmp.replace(path)
    return path
