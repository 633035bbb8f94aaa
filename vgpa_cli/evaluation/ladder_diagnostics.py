"""The ladder's diagnostics (issue 32): why a reward-only push learner does or does not learn
on a rung, measured on the learner as it is after training.

- `her_positive` — the share of HER-relabelled transitions (and of the real ones) whose
  reward is a success (0): a batch drawn from the model's own buffer (`rl.her.HerBuffer`),
  each row known for what it is by the buffer's own record (`relabelled`), never by its
  place in the batch (issue 38: SB3 2.9 puts the real rows first, and reading them the other
  way round swapped the two shares). A learner whose relabelled successes are all "the cup
  stood still where it was" learns nothing of the push from them.
- `critic_error` — the learnt critic's Q(s, a) along greedy rollouts against the discounted
  Monte-Carlo return of the same rollout, per push option: G_t = r_t + γ G_{t+1}, the last
  step's reward continued for ever past the push's end (a push that reached its sub-goal
  keeps it: 0; one cut by its cap keeps failing: r/(1 − γ)) — what the training target
  bootstraps toward, since every option end but a harvest bootstraps there. Mean signed
  (Q − G: > 0 is optimism) and absolute error, and both as a fraction of the return's range
  (`normalised`: (Q − G)·(1 − γ)/(r_max − r_min), so that learners of different γ compare;
  the rewards here span [−1, 0]). SAC's Q is soft (its targets carry the
  entropy bonus −α log π), so its error includes that bonus; TQC's is the mean of its
  quantiles; DDPG's the minimum over its critics, as its target takes it.
- `reachability` — of the states exploration visits, the share from which the sub-goal is
  reachable: exploring trials of the learner's own behaviour policy on the training scenes,
  and from a sample of their push states (always the push's first, then each later one with
  probability `p`) the tuned reactive push (`teachers.experts.PushExpert`) run for the
  push's cap in a snapshot of the world (`env.save_world`), the world put back after. The
  expert is privileged and diagnostic only: none of its steps is stored or learnt from. It
  is a lower bound on reachability (the expert is one good policy, not the best).
- The contact share (exploration trials whose cup touched the obstacle) is counted in the
  training trials themselves (`methods.imitation.collect.Explored.touched`).
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from typing import Any

import numpy as np
import torch as th

from vgpa_cli.policy.observation import scale_obs
from vgpa_cli.scenarios.model import Scenario
from vgpa_cli.teachers.bench_trial import PUSH_CAP, PushPolicy, PushStep, push_trial
from vgpa_cli.teachers.experts import PushExpert

SUCCESS = -1e-6
"""A reward at or above this is a success (the sparse rewards are 0 or negative)."""


REWARD_RANGE = 1.0
"""r_max − r_min of the low level's rewards (0.7·r_dist + 0.3·r_pose, each 0 or −1)."""


def her_positive(buffer, n: int = 4096) -> dict[str, float | None]:
    """The success share of the relabelled and of the real transitions among `n` drawn from
    a `HerBuffer`, told apart by the buffer's own record (`relabelled`); the buffer's
    generator is put back as it was, so the diagnostic changes no training."""
    state = buffer.rng.bit_generator.state
    try:
        got = buffer.sample_steps(1, n)
    except (RuntimeError, ValueError):  # nothing stored yet
        return {"her_positive": None, "real_positive": None, "her_sampled": 0}
    finally:
        buffer.rng.bit_generator.state = state
    rewards = got["packed"][0, :, buffer.column(("rewards",))].reshape(-1)
    relabelled = got["relabelled"][0]
    ok = rewards >= SUCCESS
    k = int(relabelled.sum())
    return {"her_positive": float(ok[relabelled].mean()) if k else None,
            "real_positive": float(ok[~relabelled].mean()) if n > k else None,
            "her_sampled": k}


def critic_value(model, obs: dict[str, np.ndarray], actions: np.ndarray) -> np.ndarray:
    """The critic's Q for a batch (scaled observations, actions in [−1, 1]): the minimum over
    an ensemble (what DDPG's and SAC's updates use), the mean of TQC's quantiles."""
    with th.no_grad():
        x = {k: th.as_tensor(v, dtype=th.float32) for k, v in obs.items()}
        out = model.critic(x, th.as_tensor(actions, dtype=th.float32))
        if isinstance(out, tuple):
            return th.cat(out, dim=1).min(dim=1).values.numpy()
        return out.reshape(out.shape[0], -1).mean(dim=1).numpy()


def mc_returns(rewards: Sequence[float], gamma: float) -> np.ndarray:
    """Discounted returns of one push, its last reward continued for ever (module doc)."""
    g = rewards[-1] / (1.0 - gamma)
    out = np.empty(len(rewards))
    for t in range(len(rewards) - 1, -1, -1):
        g = rewards[t] + gamma * g if t < len(rewards) - 1 else g
        out[t] = g
    return out


def critic_error(env, jobs: Sequence[tuple[Scenario, int]], policy: PushPolicy,
                 q: Callable[[dict[str, np.ndarray], np.ndarray], np.ndarray],
                 gamma: float) -> dict[str, float | None]:
    """Q − G along greedy rollouts of `policy` (module doc), over every push step of the
    trials `jobs` (scene, seed)."""
    pushes: list[list[PushStep]] = []

    def start() -> None:
        pushes.append([])

    for s, seed in jobs:
        push_trial(env, s, seed, policy, swallow=False, on_push_start=start,
                   on_push_step=lambda ps: pushes[-1].append(ps))
    steps = [ps for p in pushes for ps in p]
    if not steps:
        return {"critic_mean_error": None, "critic_abs_error": None, "critic_steps": 0}
    g = np.concatenate([mc_returns([ps.reward for ps in p], gamma) for p in pushes if p])
    obs = [scale_obs(ps.obs) for ps in steps]
    batch = {k: np.stack([o[k] for o in obs]).astype(np.float32) for k in obs[0]}
    qv = q(batch, np.stack([ps.action for ps in steps]).astype(np.float32))
    scale = (1.0 - gamma) / REWARD_RANGE  # a fraction of the return's range
    return {"critic_mean_error": float(np.mean(qv - g)),
            "critic_abs_error": float(np.mean(np.abs(qv - g))), "critic_steps": len(steps),
            "critic_mean_error_normalised": float(np.mean(qv - g) * scale),
            "critic_abs_error_normalised": float(np.mean(np.abs(qv - g)) * scale),
            "critic_mean_q": float(np.mean(qv)), "critic_mean_return": float(np.mean(g)),
            "critic_pushes_reached": float(np.mean([p[-1].info["is_success"]
                                                    for p in pushes if p]))}


def expert_reaches(env, expert: PushExpert, cap: int = PUSH_CAP) -> bool:
    """Whether the tuned push reaches the sub-goal (true world) from the env's state within
    `cap` steps; the world is put back as it was."""
    snap = env.save_world()
    try:
        obs = env.current_observation()
        for _ in range(cap):
            obs, _, term, trunc, info = env.step(expert(obs["observation"]))
            if info["is_success"]:
                return True
            if term or trunc:
                return False
        return False
    finally:
        env.restore_world(snap)


def reachability(env, jobs: Sequence[tuple[Scenario, int]], behave: PushPolicy, world,
                 rng: np.random.Generator, p: float = 0.1, per_push: int = 3
                 ) -> dict[str, Any]:
    """The share of explored push states from which the tuned push reaches the sub-goal:
    at each push's first state (`reachable_start`) and at later ones (`reachable_visited`)."""
    expert = PushExpert(world)
    first: list[bool] = []
    later: list[bool] = []
    state = {"k": 0, "n": 0}

    def start() -> None:
        state.update(k=0, n=0)
        first.append(expert_reaches(env, expert))

    def step(ps: PushStep) -> None:
        state["k"] += 1
        if not ps.option_over and state["n"] < per_push and rng.random() < p:
            state["n"] += 1
            later.append(expert_reaches(env, expert))

    for s, seed in jobs:
        push_trial(env, s, seed, behave, swallow=False, on_push_start=start,
                   on_push_step=step)
    return {"reachable_start": float(np.mean(first)) if first else None,
            "reachable_visited": float(np.mean(later)) if later else None,
            "reachable_probes": len(first) + len(later)}
