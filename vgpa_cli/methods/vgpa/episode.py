"""One training episode of Algorithm 1 (its lines 3–22) and the epoch's greedy validation.

Per primitive step two transitions are stored: the low level's (s, a, r, s′, g^L) into the
running option's own HER buffer — π_push's or π_grasp's; each option execution is one HER
episode, relabelled at sample time (lines 18–22) — and the high level's intra-option
(s, g^H, o, r^H, s′, β, done) into DIOL's. After the episode each option's model trains on its
own buffer in proportion to the steps it acted (line 24), then DIOL (line 25).

High-level episode ends: g^H reached (r^H = 0, done), the trial failed (done, stored at the
value floor −1/(1 − γ): g^h can never reach g^H again, which is −1 for ever), or the time limit
(not done: bootstrapped). With g^H = (1, 0) the episode ends once the obstacles are separated.

A share of training episodes start from a curriculum start (`methods.vgpa.curriculum`); their
first option is that start's option. A push whose sub-goal held in the true world when it
ended offers the world to the curriculum's pool (where a grasp really begins).
"""

from __future__ import annotations

import math

import numpy as np

from vgpa_cli.rl import sb3_adapter as sb3
from vgpa_cli.evaluation.measure import run_greedy_trial
from vgpa_cli.evaluation.parallel import trial_map
from vgpa_cli.policy.observation import HARVEST_GOAL, SEPARATE_GOAL
from vgpa_cli.policy.observation import high_level_obs, unscale_goal, unscale_obs
from vgpa_cli.envs import rewards as R
from vgpa_cli.policy.observation import available_options
from vgpa_cli.scenarios.model import Scenario
from vgpa_cli.methods.vgpa.build import OPTIONS, Agent
from vgpa_cli.training.contract import EpisodeResult, validation_seed


def sample_high_goal(agent: Agent, rng: np.random.Generator) -> np.ndarray:
    """Line 3: g^H — mostly the harvest, sometimes only the separation when there is something
    to separate (a scene already clear would end a separation episode before its first step)."""
    if (agent.env.base.vision_guided_option() == R.PUSH
            and rng.random() < agent.cfg.high.separate_goal_prob):
        return SEPARATE_GOAL.copy()
    return HARVEST_GOAL.copy()


def run_episode(agent: Agent, scenario: Scenario, vision_guided: bool, epsilon: float,
                rng: np.random.Generator) -> EpisodeResult:
    """Lines 3–22 of Algorithm 1 for one episode: options chosen by the vision-guided module
    (VG episodes) or ε-greedy DIOL, low-level actions by the option's PAES, the buffers
    filled."""
    env, high, cfg = agent.env, agent.high, agent.cfg
    seed = int(rng.integers(2**31 - 1))
    start = agent.curriculum.draw(scenario, rng, env.base)
    if start is None:
        obs = env.new_trial(seed=seed, scenario=scenario)
    else:
        scenario = start.scenario
        obs = env.new_trial(seed=seed, scenario=start.load, snapshot=start.snapshot)
    goal = HARVEST_GOAL.copy() if start else sample_high_goal(agent, rng)  # line 3
    task = env.base.cfg.task

    def avail(o):  # the options open at a state (None: all, the paper's)
        return available_options(unscale_obs(o["observation"]), task, cfg.high.push_initiation) \
            if cfg.high.initiation_sets else None

    floor = -1.0 / (1.0 - cfg.high.gamma)
    options: list[dict] = []
    info: dict = {"harvest_success": False, "failure_reason": None}
    steps, goal_met = 0, False
    while not env.trial_over and not goal_met:                           # line 9: steps M3
        s_high = high_level_obs(obs["observation"])
        if start is not None and not options:                             # the curriculum's
            option, source = start.option, "curriculum"                   # first option
        elif vision_guided:                                               # lines 4–5
            option, source = env.base.vision_guided_option(), "vision"
        else:                                                             # lines 6–7, 10–11
            option, source = high.act(s_high, goal, epsilon, rng, avail(obs)), "policy"
        low = agent.low[option]
        obs = env.begin_option(option)
        record = {"option": option, "source": source, "steps": 0, "achieved": False}
        furthest: tuple[float, object] = (MID_PUSH_FROM, None)  # (offset, world) of a push
        segment: list[tuple] = []  # the option's high-level steps (`high_returns = "option"`)
        decided = (source == "vision", avail(obs))  # the rule's decision, at the option's start
        while True:                                                       # line 12
            action, buffer_action = sb3.behaviour_action(low, obs, cfg.low.learning_starts)  # 13
            next_obs, reward, term, trunc, info = env.step(action)        # line 14
            steps += 1
            record["steps"] += 1
            option_over = bool(term or trunc)
            sb3.store_transition(                                         # line 15 (+ HER)
                low, obs, next_obs, buffer_action, reward, option_over,
                {"TimeLimit.truncated": bool(trunc and not term)})
            # the high level's intra-option transition, at every primitive step
            s_next = high_level_obs(next_obs["observation"])
            r_high = float(R.high_level_reward(goal, env.base.high_level_achieved()))
            goal_met = r_high == 0.0
            failed = env.trial_over and not info["harvest_success"] and (
                info["failure_reason"] != "timeout")
            step = (s_high, floor if failed else r_high, s_next, option_over,
                    goal_met or failed, avail(next_obs))
            if cfg.high.returns == "option":
                segment.append(step)
            else:
                first = record["steps"] == 1
                high.store(s_high, goal, option, step[1], s_next, ended=option_over,
                           done=step[4], next_avail=step[5], guided=first and decided[0],
                           avail=decided[1] if first else None)
            s_high, obs = s_next, next_obs
            if option == R.PUSH and agent.curriculum.midpush > 0 and not option_over:
                furthest = _further(env, obs, furthest)
            if option_over or goal_met:
                record["achieved"] = bool(info["is_success"])
                break
        store_option_returns(high, goal, option, segment, cfg.high.gamma, decided)
        if goal_met and not option_over:
            # a separation episode stopped mid-option: close the HER episode there
            sb3.close_her_episode(low.replay_buffer)
        if option == R.PUSH and record["achieved"] and not env.trial_over:
            agent.curriculum.offer(env.base, scenario, rng)  # where a grasp really begins
        elif option == R.PUSH and furthest[1] is not None:
            agent.curriculum.offer_progress(furthest[1], scenario, rng)  # progress kept
        if start is not None and not options:
            agent.curriculum.report(start, record["achieved"])
        options.append(record)
    return EpisodeResult(scenario, vision_guided, goal, int(bool(info["harvest_success"])),
                         info["failure_reason"], steps, options,
                         start=start.kind if start else "scenario")


def store_option_returns(high, goal, option: int, segment: list[tuple], gamma: float,
                         decided: tuple[bool, object] = (False, None)) -> None:
    """An option's high-level steps (s, r, s′, ended, done, options open at s′), each stored
    with its discounted
    return to the option's end and s′ the state it ended in (`methods.vgpa.diol`: the target
    bootstraps there with γ^k, k the steps between). `decided`: whether the vision-guided
    rule chose the option, and the options open where it did (its first step)."""
    if not segment:
        return
    _, _, s_end, ended, done, avail_end = segment[-1]
    ret, discount = 0.0, 1.0
    for k, (s, r, *_) in reversed(list(enumerate(segment))):
        ret = r + gamma * ret
        discount *= gamma
        high.store(s, goal, option, ret, s_end, ended=ended, done=done, discount=discount,
                   next_avail=avail_end, guided=k == 0 and decided[0],
                   avail=decided[1] if k == 0 else None)


MID_PUSH_FROM = 0.010
"""A push's progress is recorded once its obstacle is this far off the target (m) and a
further `MID_PUSH_STEP` on at each new record, short of Eq. 8's band."""
MID_PUSH_STEP = 0.003


def _further(env, obs, furthest: tuple[float, object]) -> tuple[float, object]:
    """(offset, snapshot) of the furthest the running push has got its obstacle, short of the
    band and with the target in place (the true world's achieved goal: training only)."""
    goal = unscale_goal(obs["achieved_goal"])
    offset = float(goal[R.I_OFFSET])
    task = env.base.cfg.task
    if offset >= furthest[0] + (MID_PUSH_STEP if furthest[1] is not None else 0.0) and \
            offset < task.push_band[0] and \
            float(np.linalg.norm(goal[R.I_DISP])) <= task.stay_put:
        return offset, env.base.snapshot()
    return furthest


def optimise(agent: Agent, result: EpisodeResult) -> None:
    """Lines 24–25: each option's DDPG in proportion to the steps it acted in the episode
    (on its own buffer only), then DIOL in proportion to all of them."""
    cfg = agent.cfg
    for j in OPTIONS if cfg.low.learns else ():
        acted = sum(o["steps"] for o in result.options if o["option"] == j)
        if acted:
            sb3.train_after_episode(agent.low[j], acted, cfg.low.update_ratio, cfg.low.batch_size,
                                    cfg.low.learning_starts)
    agent.high.train(math.ceil(result.steps * cfg.high.update_ratio))


def validate(agent: Agent) -> dict:
    """Greedy validation on the fixed scenes, from their own starts in the run's nominal
    world (no curriculum, no domain randomisation):

    - `high_success` (harvests) and `low_success` (options whose sub-goal held in the true
      world when they ended) with options from π^H — Fig. 2/3's curves;
    - `stage_success`: per option, the share of its executions that reached their sub-goal,
      over that pass and a second one with the options taken from the vision-guided module —
      every scene with an obstacle in its ROI exercises the push — so each stage's skill is
      measured whatever π^H prefers. PAES's S (Eqs. 5–6) smooths this greedy
      measure, not the exploring behaviour's own success: measured on the behaviour, a
      stage explored at α ≈ 0.3 could never show what its policy has learnt, and its
      exploration would never shrink."""
    controller = agent.controller()
    base = agent.env.base
    shift, base.shift = base.shift, None
    wins, options, achieved = 0, 0, 0
    tried = {j: 0 for j in OPTIONS}
    reached = {j: 0 for j in OPTIONS}
    n = len(agent.val_scenes)
    jobs = [(s, schedule) for schedule in ("policy", "vision") for s in agent.val_scenes]

    def one(job):
        controller.schedule = job[1]
        return run_greedy_trial(base, controller, job[0], validation_seed(job[0]))

    try:  # every trial keeps its seed, so the workers' outcomes are one process's
        for k, r in enumerate(trial_map(one, jobs)):
            if k < n:
                wins += r["success"]
                options += r["n_options"]
                achieved += r["options_achieved"]
            for o in r["options"]:
                tried[o.option] += 1
                reached[o.option] += int(o.achieved)
    finally:
        base.shift = shift
    agent.env.trial_over = True  # the option env must start a fresh trial next
    return {"high_success": wins / len(agent.val_scenes),
            "low_success": achieved / options if options else 0.0,
            "stage_success": [reached[j] / tried[j] if tried[j] else None for j in OPTIONS]}
