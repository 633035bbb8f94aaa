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
from dataclasses import dataclass, field

import numpy as np

from vgpa_cli.agents.controller import HARVEST_GOAL, SEPARATE_GOAL, run_greedy_trial
from vgpa_cli.agents.low_level import high_level_obs
from vgpa_cli.envs import rewards as R
from vgpa_cli.scenarios.model import Scenario
from vgpa_cli.training.build import Agent, obs_batch


@dataclass
class EpisodeResult:
    scenario: Scenario
    vision_guided: bool
    goal: np.ndarray
    success: int
    failure_reason: str | None
    steps: int
    options: list[dict] = field(default_factory=list)
    """Per option: option, source, steps, achieved."""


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
            low._last_obs = obs_batch(obs)
            action, buffer_action = low._sample_action(cfg.learning_starts)  # line 13: PAES
            next_obs, reward, term, trunc, info = env.step(action[0])     # line 14
            low.num_timesteps += 1
            steps += 1
            record["steps"] += 1
            option_over = bool(term or trunc)
            low.replay_buffer.add(                                        # line 15 (+ HER)
                obs_batch(obs), obs_batch(next_obs), buffer_action,
                np.array([reward], np.float32), np.array([option_over]),
                [{"TimeLimit.truncated": bool(trunc and not term), "failed": info["failed"]}])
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
            _close_her_episode(agent)
        options.append(record)
    return EpisodeResult(scenario, vision_guided, goal, int(bool(info["harvest_success"])),
                         info["failure_reason"], steps, options)


def _close_her_episode(agent: Agent) -> None:
    """Mark the last stored low-level transition as an episode end (a time-limit truncation:
    it bootstraps), so HER can sample the option segment that was cut short."""
    rb = agent.low.replay_buffer
    pos = (rb.pos - 1) % rb.buffer_size
    rb.dones[pos] = 1.0
    rb.timeouts[pos] = 1.0
    rb._compute_episode_length(0)  # noqa: SLF001 - HER's own bookkeeping of episode bounds


def optimise(agent: Agent, env_steps: int) -> None:
    """Lines 24–25: DDPG then DIOL gradient steps in proportion to the episode's steps."""
    cfg, low = agent.cfg, agent.low
    if low.num_timesteps >= cfg.learning_starts:
        n = math.ceil(env_steps * cfg.update_ratio)
        if n > 0:
            low.train(gradient_steps=n, batch_size=cfg.low_batch_size)
    agent.high.train(math.ceil(env_steps * cfg.high_update_ratio))


def validation_seed(scenario: Scenario) -> int:
    """A fixed reset seed per validation scene: every epoch meets the same worlds and noise."""
    return int(np.random.SeedSequence([int(scenario.seed), 7]).generate_state(1)[0])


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
