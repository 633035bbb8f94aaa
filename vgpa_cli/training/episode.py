"""One training episode of Algorithm 1 (its lines 3–22) and the epoch's greedy validation.

Per primitive step two transitions are stored: the low level's (s, a, r, s′, g^L) into SB3's
`HerReplayBuffer` — each option execution is one HER episode, relabelled at sample time
(lines 18–22) — and the high level's intra-option (s, g^H, o, r^H, s′, β, done) into DIOL's.

High-level episode ends: g^H reached (r^H = 0, done), the trial failed (done, stored at the
value floor −1/(1 − γ): g^h can never reach g^H again, which is −1 for ever), or the time limit
(not done: bootstrapped). With g^H = (1, 0) the episode ends once the obstacles are separated.
"""

from __future__ import annotations

import math

import numpy as np

from vgpa_cli.agents import sb3_adapter as sb3
from vgpa_cli.agents.controller import HARVEST_GOAL, SEPARATE_GOAL, run_greedy_trial
from vgpa_cli.agents.low_level import high_level_obs
from vgpa_cli.envs import rewards as R
from vgpa_cli.scenarios.model import Scenario
from vgpa_cli.training.build import Agent
from vgpa_cli.training.contract import EpisodeResult, validation_seed


def sample_high_goal(agent: Agent, rng: np.random.Generator) -> np.ndarray:
    """Line 3: g^H — mostly the harvest, sometimes only the separation when there is something
    to separate (a scene already clear would end a separation episode before its first step)."""
    if (agent.env.base.vision_guided_option() == R.PUSH
            and rng.random() < agent.cfg.separate_goal_prob):
        return SEPARATE_GOAL.copy()
    return HARVEST_GOAL.copy()


def run_episode(agent: Agent, scenario: Scenario, vision_guided: bool, epsilon: float,
                rng: np.random.Generator) -> EpisodeResult:
    """Lines 3–22 of Algorithm 1 for one episode: options chosen by the vision-guided module
    (VG episodes) or ε-greedy DIOL, low-level actions by PAES, both buffers filled."""
    env, low, high, cfg = agent.env, agent.low, agent.high, agent.cfg
    obs = env.new_trial(seed=int(rng.integers(2**31 - 1)), scenario=scenario)
    goal = sample_high_goal(agent, rng)                                   # line 3
    floor = -1.0 / (1.0 - cfg.high_gamma)
    options: list[dict] = []
    info: dict = {"harvest_success": False, "failure_reason": None}
    steps, goal_met = 0, False
    while not env.trial_over and not goal_met:                           # line 9: steps M3
        s_high = high_level_obs(obs["observation"])
        if vision_guided:                                                 # lines 4–5
            option, source = env.base.vision_guided_option(), "vision"
        else:                                                             # lines 6–7, 10–11
            option, source = high.act(s_high, goal, epsilon, rng), "policy"
        obs = env.begin_option(option)
        record = {"option": option, "source": source, "steps": 0, "achieved": False}
        while True:                                                       # line 12
            action, buffer_action = sb3.behaviour_action(low, obs, cfg.learning_starts)  # 13
            next_obs, reward, term, trunc, info = env.step(action)        # line 14
            steps += 1
            record["steps"] += 1
            option_over = bool(term or trunc)
            sb3.store_transition(                                         # line 15 (+ HER)
                low, obs, next_obs, buffer_action, reward, option_over,
                {"TimeLimit.truncated": bool(trunc and not term), "failed": info["failed"]})
            # the high level's intra-option transition, at every primitive step
            s_next = high_level_obs(next_obs["observation"])
            r_high = float(R.high_level_reward(goal, env.base.high_level_achieved()))
            goal_met = r_high == 0.0
            failed = env.trial_over and not info["harvest_success"] and (
                info["failure_reason"] != "timeout")
            high.store(s_high, goal, option, floor if failed else r_high, s_next,
                       ended=option_over, done=goal_met or failed)
            s_high, obs = s_next, next_obs
            if option_over or goal_met:
                record["achieved"] = bool(info["is_success"])
                break
        if goal_met and not option_over:
            # a separation episode stopped mid-option: close the HER episode there
            sb3.close_her_episode(low.replay_buffer)
        options.append(record)
    return EpisodeResult(scenario, vision_guided, goal, int(bool(info["harvest_success"])),
                         info["failure_reason"], steps, options)


def optimise(agent: Agent, env_steps: int) -> None:
    """Lines 24–25: DDPG then DIOL gradient steps in proportion to the episode's steps."""
    cfg = agent.cfg
    sb3.train_after_episode(agent.low, env_steps, cfg.update_ratio, cfg.low_batch_size,
                            cfg.learning_starts)
    agent.high.train(math.ceil(env_steps * cfg.high_update_ratio))


def validate(agent: Agent) -> dict[str, float]:
    """Greedy validation on the fixed scenes: high-level success (harvests) and low-level
    success (options that reached their sub-goal)."""
    controller = agent.controller()
    base = agent.env.base
    wins, options, achieved = 0, 0, 0
    for s in agent.val_scenes:
        r = run_greedy_trial(base, controller, s, validation_seed(s))
        wins += r["success"]
        options += r["n_options"]
        achieved += r["options_achieved"]
    agent.env.trial_over = True  # the option env must start a fresh trial next
    return {"high_success": wins / len(agent.val_scenes),
            "low_success": achieved / options if options else 0.0}
