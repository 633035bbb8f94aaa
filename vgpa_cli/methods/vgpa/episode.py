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

**Played, then applied.** An episode is a function of the networks it acts with and of its
`EpisodeSpec` alone — its scene, whether it is vision-guided, its curriculum start (drawn by
the loop) and its seed, from which every draw of the episode comes (the env's reset, g^H,
ε-greedy, PAES's noise, SB3's warm-up): `play_episode` acts and *records* what it would
store (the transitions, the high level's steps, the curriculum's offers, PAES's counts)
without touching a buffer or a counter, and `apply_episode` stores the record into the
agent. So an episode plays the same in this process or in the loop's twin
(`evaluation.parallel.Twin`), and two episodes can play at once on two cores.
"""

from __future__ import annotations

import math
from collections.abc import Iterator
from contextlib import contextmanager
from dataclasses import dataclass, field

import numpy as np

from vgpa_cli.rl import sb3_adapter as sb3
from vgpa_cli.evaluation.measure import run_greedy_trial
from vgpa_cli.evaluation.parallel import Twin, trial_map, twin_map
from vgpa_cli.policy.observation import HARVEST_GOAL, SEPARATE_GOAL
from vgpa_cli.policy.observation import high_level_obs, unscale_goal, unscale_obs
from vgpa_cli.envs import rewards as R
from vgpa_cli.policy.observation import available_options
from vgpa_cli.scenarios.model import Scenario
from vgpa_cli.methods.vgpa.build import OPTIONS, Agent
from vgpa_cli.methods.vgpa.curriculum import Start
from vgpa_cli.training.contract import EpisodeResult, validation_seed


EPISODE_STREAM, PAES_STREAM = 0x4550, 0x5041
"""The episode's own generator: (its seed, EPISODE_STREAM); each option's PAES noise and
SB3 warm-up: (its seed, PAES_STREAM + option)."""


@dataclass
class EpisodeSpec:
    """What an episode is, besides the networks it acts with."""

    scenario: Scenario
    vision_guided: bool
    seed: int
    """The env's reset seed, and the root of every other draw of the episode."""
    start: Start | None = None
    """A curriculum start (drawn by the loop from its own generator and pool), or None."""


def draw_spec(agent: Agent, scenario: Scenario, vision_guided: bool,
              rng: np.random.Generator) -> EpisodeSpec:
    """The loop's draws for one episode, in the loop's generator: its seed, its start."""
    seed = int(rng.integers(2**31 - 1))
    return EpisodeSpec(scenario, vision_guided, seed,
                       agent.curriculum.draw(scenario, rng, agent.env.base))


@dataclass
class EpisodeRecord:
    """What a played episode stores, in the order it stored it (`apply_episode`)."""

    result: EpisodeResult
    low: list[tuple] = field(default_factory=list)
    """(option, obs, next_obs, buffer action, reward, done, truncated) per step, and
    (option, None, …) where a HER episode was closed mid-option."""
    high: list[tuple[tuple, dict]] = field(default_factory=list)
    """DIOL's `store` calls (args, kwargs)."""
    curriculum: list[tuple] = field(default_factory=list)
    """("offer", snapshot, scene), ("progress", snapshot, scene), ("report", start, ok)."""
    modes: dict[int, dict[str, int]] = field(default_factory=dict)
    """PAES's branch counts of each option's behaviour in the episode."""


class _HighRecorder:
    """DIOL as the episode sees it: acting is DIOL's own, storing is recorded."""

    def __init__(self, high, record: EpisodeRecord) -> None:
        self.high, self.record = high, record

    def act(self, *args, **kwargs):
        return self.high.act(*args, **kwargs)

    def store(self, *args, **kwargs) -> None:
        self.record.high.append((args, kwargs))


@contextmanager
def _acting(agent: Agent, seed: int) -> Iterator[dict[int, dict[str, int]]]:
    """The low models act with the episode's own generators and count their own steps (for
    SB3's warm-up) as if they stored them; everything is put back after, and the branch
    counts of the episode are what the manager yields."""
    kept = {j: (m.explore_rng, m.action_space.np_random, m.num_timesteps,
                dict(getattr(m, "mode_counts", {}))) for j, m in agent.low.items()}
    for j, m in agent.low.items():
        m.explore_rng = np.random.default_rng([seed, PAES_STREAM + j])
        m.action_space.seed(int(np.random.SeedSequence([seed, PAES_STREAM + j])
                                .generate_state(1)[0]))
    modes: dict[int, dict[str, int]] = {}
    try:
        yield modes
    finally:
        for j, m in agent.low.items():
            rng, space_rng, steps, counts = kept[j]
            if hasattr(m, "mode_counts"):
                modes[j] = {k: m.mode_counts[k] - counts.get(k, 0) for k in m.mode_counts}
                m.mode_counts.clear()
                m.mode_counts.update(counts)
            m.explore_rng, m.action_space._np_random, m.num_timesteps = rng, space_rng, steps


def play_episode(agent: Agent, spec: EpisodeSpec, epsilon: float) -> EpisodeRecord:
    """Lines 3–22 of Algorithm 1 for one episode: options chosen by the vision-guided module
    (VG episodes) or ε-greedy DIOL, low-level actions by the option's PAES — recorded, not
    stored (module doc)."""
    env, cfg = agent.env, agent.cfg
    rng = np.random.default_rng([spec.seed, EPISODE_STREAM])
    start, scenario = spec.start, spec.scenario
    out = EpisodeRecord(result=None)  # type: ignore[arg-type]
    high = _HighRecorder(agent.high, out)
    if start is None:
        obs = env.new_trial(seed=spec.seed, scenario=scenario)
    else:
        scenario = start.scenario
        obs = env.new_trial(seed=spec.seed, scenario=start.load, snapshot=start.snapshot)
    goal = HARVEST_GOAL.copy() if start else sample_high_goal(agent, rng)  # line 3
    task = env.base.cfg.task

    def avail(o):  # the options open at a state (None: all, the paper's)
        return available_options(unscale_obs(o["observation"]), task, cfg.high.push_initiation) \
            if cfg.high.initiation_sets else None

    floor = -1.0 / (1.0 - cfg.high.gamma)
    options: list[dict] = []
    info: dict = {"harvest_success": False, "failure_reason": None}
    steps, goal_met = 0, False
    with _acting(agent, spec.seed) as modes:
        while not env.trial_over and not goal_met:                       # line 9: steps M3
            s_high = high_level_obs(obs["observation"])
            if start is not None and not options:                         # the curriculum's
                option, source = start.option, "curriculum"               # first option
            elif spec.vision_guided:                                      # lines 4–5
                option, source = env.base.vision_guided_option(), "vision"
            else:                                                         # lines 6–7, 10–11
                option, source = high.act(s_high, goal, epsilon, rng, avail(obs)), "policy"
            low = agent.low[option]
            obs = env.begin_option(option)
            record = {"option": option, "source": source, "steps": 0, "achieved": False}
            furthest: tuple[float, object] = (MID_PUSH_FROM, None)  # (offset, world) of a push
            segment: list[tuple] = []  # the option's high-level steps (`high.returns = "option"`)
            decided = (source == "vision", avail(obs))  # the rule's decision, at its start
            while True:                                                   # line 12
                action, buffer_action = sb3.behaviour_action(low, obs,
                                                             cfg.low.learning_starts)  # 13
                next_obs, reward, term, trunc, info = env.step(action)    # line 14
                steps += 1
                record["steps"] += 1
                option_over = bool(term or trunc)
                out.low.append((option, obs, next_obs, buffer_action, reward, option_over,
                                bool(trunc and not term)))                # line 15 (+ HER)
                low.num_timesteps += 1  # as storing it would (SB3's warm-up reads it)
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
                out.low.append((option, None, None, None, None, None, None))
            if option == R.PUSH and record["achieved"] and not env.trial_over:
                if agent.curriculum.share > 0:  # where a grasp really begins
                    out.curriculum.append(("offer", env.base.snapshot(), scenario))
            elif option == R.PUSH and furthest[1] is not None:
                out.curriculum.append(("progress", furthest[1], scenario))  # progress kept
            if start is not None and not options:
                out.curriculum.append(("report", start, record["achieved"]))
            options.append(record)
    out.modes = modes
    out.result = EpisodeResult(scenario, spec.vision_guided, goal,
                               int(bool(info["harvest_success"])), info["failure_reason"],
                               steps, options, start=start.kind if start else "scenario")
    return out


def apply_episode(agent: Agent, record: EpisodeRecord, rng: np.random.Generator) -> None:
    """Store a played episode into the agent: its transitions into each option's HER buffer
    (counting them), DIOL's steps, the curriculum's offers and reports (drawing from the
    loop's generator), PAES's counts."""
    for option, obs, next_obs, action, reward, done, truncated in record.low:
        model = agent.low[option]
        if obs is None:
            sb3.close_her_episode(model.replay_buffer)
            continue
        sb3.store_transition(model, obs, next_obs, action, reward, done,
                             {"TimeLimit.truncated": truncated})
    for args, kwargs in record.high:
        agent.high.store(*args, **kwargs)
    for op, *item in record.curriculum:
        if op == "offer":
            agent.curriculum.offer_snapshot(item[0], item[1], rng)
        elif op == "progress":
            agent.curriculum.offer_progress(item[0], item[1], rng)
        else:
            agent.curriculum.report(item[0], item[1])
    for j, counts in record.modes.items():
        for k, n in counts.items():
            agent.low[j].mode_counts[k] += n


def run_episode(agent: Agent, scenario: Scenario, vision_guided: bool, epsilon: float,
                rng: np.random.Generator) -> EpisodeResult:
    """Lines 3–22 for one episode, here and now: drawn, played and applied."""
    record = play_episode(agent, draw_spec(agent, scenario, vision_guided, rng), epsilon)
    apply_episode(agent, record, rng)
    return record.result


def sample_high_goal(agent: Agent, rng: np.random.Generator) -> np.ndarray:
    """Line 3: g^H — mostly the harvest, sometimes only the separation when there is something
    to separate (a scene already clear would end a separation episode before its first step)."""
    if (agent.env.base.vision_guided_option() == R.PUSH
            and rng.random() < agent.cfg.high.separate_goal_prob):
        return SEPARATE_GOAL.copy()
    return HARVEST_GOAL.copy()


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


# ---------------------------------------------------------------------------- two at once
def load_acting(agent: Agent, state: dict) -> None:
    """A twin's job: act from now on as the agent `state` was taken from."""
    agent.load_acting_state(state)


def play(agent: Agent, spec: EpisodeSpec, epsilon: float) -> EpisodeRecord:
    """A twin's job (and this process's): `play_episode`."""
    return play_episode(agent, spec, epsilon)


def play_episodes(agent: Agent, twin: Twin | None, specs: list[EpisodeSpec],
                  epsilon: float) -> list[EpisodeRecord]:
    """The episodes of `specs`, with the agent's current networks: every other one in the
    twin (synced first) when there is one, the records in the specs' order — the same
    records either way, since an episode is a function of its spec and the networks."""
    if twin is not None and len(specs) > 1:
        twin.submit(load_acting, agent.acting_state())
        twin.result()
    return twin_map(twin if len(specs) > 1 else None, agent, play,
                    [(spec, epsilon) for spec in specs])


def _validation_trial(agent: Agent, scene: Scenario, schedule: str) -> dict:
    controller = agent.controller()
    controller.schedule = schedule
    base = agent.env.base
    shift, base.shift = base.shift, None
    try:
        return run_greedy_trial(base, controller, scene, validation_seed(scene))
    finally:
        base.shift = shift
        agent.env.trial_over = True  # the option env must start a fresh trial next


def validate(agent: Agent, twin: Twin | None = None) -> dict:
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
      exploration would never shrink.

    Every trial keeps its seed, so the outcomes are one process's whether the trials run
    here, in the loop's twin (`twin`, synced first) or in forked workers (no twin)."""
    wins, options, achieved = 0, 0, 0
    tried = {j: 0 for j in OPTIONS}
    reached = {j: 0 for j in OPTIONS}
    n = len(agent.val_scenes)
    jobs = [(s, schedule) for schedule in ("policy", "vision") for s in agent.val_scenes]
    if twin is not None:
        twin.submit(load_acting, agent.acting_state())
        twin.result()
        results = twin_map(twin, agent, _validation_trial, jobs)
    else:
        results = list(trial_map(lambda job: _validation_trial(agent, *job), jobs))
    for k, r in enumerate(results):
        if k < n:
            wins += r["success"]
            options += r["n_options"]
            achieved += r["options_achieved"]
        for o in r["options"]:
            tried[o.option] += 1
            reached[o.option] += int(o.achieved)
    agent.env.trial_over = True  # the option env must start a fresh trial next
    return {"high_success": wins / len(agent.val_scenes),
            "low_success": achieved / options if options else 0.0,
            "stage_success": [reached[j] / tried[j] if tried[j] else None for j in OPTIONS]}
