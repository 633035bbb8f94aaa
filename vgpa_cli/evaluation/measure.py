"""What the true world says about a controller's options: measurement, never an input.

A robot's controller (`policy.controller`) decides on perception alone. Validation and the
diagnoses still want to know whether each option's sub-goal really held when it ended — the
low-level success of the training curve (Fig. 2/3) — and that reads the simulator's true
state. It lives here, installed on a controller by whoever measures (`measured`).
"""

from __future__ import annotations

from typing import Any

import numpy as np

from vgpa_cli.envs import rewards as R
from vgpa_cli.policy.controller import HierarchicalController


def true_reached(env: Any, obs: dict[str, np.ndarray] | None, info: dict | None) -> bool:
    """The ending option's sub-goal in the true world: at an option's end, the env's reward
    of the true achieved goal against the desired one (0 = reached); at the trial's end, the
    env's own `is_success`."""
    if info is not None:
        return bool(info.get("is_success"))
    assert env is not None and obs is not None
    return float(env.compute_reward(obs["achieved_goal"], obs["desired_goal"], {})) == 0.0


def measured(controller: HierarchicalController) -> HierarchicalController:
    """`controller` with the true-world measurement of its options installed."""
    controller.measure = true_reached
    return controller


def run_greedy_trial(env, controller: HierarchicalController, scenario, seed: int) -> dict:
    """One greedy trial on the harvest env `env`, its options measured: what validation
    records per scene."""
    measured(controller)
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
