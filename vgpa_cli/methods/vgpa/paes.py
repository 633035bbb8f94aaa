"""PAES — the progressive adaptive exploration strategy (paper Sec. III-C, Eqs. 4–6).

A stage j is an option (0 push, 1 grasp). Per stage the behaviour policy mixes three ways of
acting (Eq. 4): a uniform random action with probability α_j, the guiding policy of the highest
mastered stage g plus N(0, (κσ_j)²) with probability γ_j, and the current policy plus
N(0, σ_j²) otherwise. After every epoch the schedule follows the smoothed per-stage success S:
α_j = c_α(1 − S[j]), σ_j = c_σ(1 − S[j]) (Eq. 5) and γ_j = clip(c_g(S[g] − S[j])₊, γ_min,
γ_max) (Eq. 6), γ_j = 0 while no other stage is mastered.

With one policy per option (DESIGN §5) "a policy learned from a previously mastered stage" has
to be decided (`guide`, docs/decisions/agent.md): `best` (the default) — the stage's own policy as it
was when its smoothed success last peaked, once that peak reached mastery, so S[g] is that
peak and a stage that regresses is pulled back to what it could do; `other` — the literal
reading, the highest mastered *other* option's policy asked for this stage's goal (the push
guided by the grasp: measured to make the push rise like a grasp); `none` — γ = 0.
`PaesDDPG` is SB3's DDPG with `_sample_action` overridden: its warm-up branch is kept, and the
buffer action is the behaviour action (the action space is already [−1, 1]). One `PaesDDPG`
serves one stage (`stage`); the loop hands it its guide (`guide_actor`).
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from dataclasses import asdict, dataclass, field
from typing import Any

import numpy as np
import torch as th
from stable_baselines3 import DDPG
from stable_baselines3.common.utils import polyak_update
from torch.nn import functional as F

UNIFORM, GUIDE, POLICY = "uniform", "guide", "policy"
ACTION_L2 = 1.0
"""The actor's L2 penalty on its actions in [−1, 1] (openai/baselines HER's `action_l2`)."""


# ---------------------------------------------------------------------------- Eqs. 4–6
def update_exploration(s_j: float, c_alpha: float, c_sigma: float) -> tuple[float, float]:
    """Eq. 5: (α_j, σ_j) = (c_α·(1 − S[j]), c_σ·(1 − S[j]))."""
    gap = 1.0 - float(s_j)
    return c_alpha * gap, c_sigma * gap


def guiding_probability(s_g: float | None, s_j: float, c_g: float, gamma_min: float,
                        gamma_max: float) -> float:
    """Eq. 6: γ_j = clip(c_g·(S[g] − S[j])₊, γ_min, γ_max); 0 with no mastered stage g."""
    if s_g is None:
        return 0.0
    return float(np.clip(c_g * max(float(s_g) - float(s_j), 0.0), gamma_min, gamma_max))


def highest_mastered_stage(success: Sequence[float], stage: int, threshold: float) -> int | None:
    """The highest stage other than `stage` whose smoothed success reached `threshold`."""
    mastered = [g for g, s in enumerate(success) if g != stage and s >= threshold]
    return max(mastered) if mastered else None


@dataclass
class PaesSchedule:
    """The exploration parameters of every stage, and the smoothed success they came from."""

    alpha: list[float]
    sigma: list[float]
    gamma: list[float]
    guide: list[int | None]
    """The guiding stage g of each stage j (None: nothing mastered yet; j itself: its own
    best snapshot)."""
    success: list[float] = field(default_factory=lambda: [0.0, 0.0])
    """S: smoothed success of each stage."""
    best: list[float] = field(default_factory=lambda: [0.0, 0.0])
    """The highest S each stage has reached (the `best` guide's S[g])."""

    def to_dict(self) -> dict[str, Any]:
        return asdict(self)

    @classmethod
    def from_dict(cls, d: dict[str, Any]) -> PaesSchedule:
        return cls(**d)


GUIDES = ("best", "other", "none")


def paes_schedule(success: Sequence[float], *, c_alpha: float, c_sigma: float, c_g: float,
                  gamma_min: float, gamma_max: float, mastery: float, guide: str = "other",
                  best: Sequence[float] | None = None) -> PaesSchedule:
    """Eqs. 5 and 6 for every stage at once, from the smoothed per-stage success S (and, for
    the `best` guide, each stage's best S so far; see the module doc)."""
    if guide not in GUIDES:
        raise ValueError(f"unknown PAES guide '{guide}' ({', '.join(GUIDES)})")
    best = [max(float(b), float(s)) for b, s in zip(best or success, success)]
    alpha, sigma, gamma, guides = [], [], [], []
    for j, s_j in enumerate(success):
        a, sg = update_exploration(s_j, c_alpha, c_sigma)
        if guide == "other":
            g = highest_mastered_stage(success, j, mastery)
            s_g = None if g is None else success[g]
        elif guide == "best" and best[j] >= mastery:
            g, s_g = j, best[j]
        else:
            g, s_g = None, None
        gm = guiding_probability(s_g, s_j, c_g, gamma_min, gamma_max)
        alpha.append(a)
        sigma.append(sg)
        gamma.append(min(gm, 1.0 - a))  # the three probabilities of Eq. 4 must sum to 1
        guides.append(g)
    return PaesSchedule(alpha, sigma, gamma, guides, [float(s) for s in success], best)


def paes_mode(u: float, alpha: float, gamma: float) -> str:
    """Which branch of Eq. 4 a uniform draw u ∈ [0, 1) selects: [0, α) uniform,
    [α, α + γ) guide, the rest the current policy."""
    if u < alpha:
        return UNIFORM
    if u < alpha + gamma:
        return GUIDE
    return POLICY


def paes_action(rng: np.random.Generator, current: np.ndarray,
                guide: np.ndarray | Callable[[], np.ndarray] | None, *, alpha: float,
                gamma: float, sigma: float, kappa: float) -> tuple[np.ndarray, str]:
    """Eq. 4: one behaviour action in [−1, 1] and the branch that produced it.

    `current` is π_j(s) and `guide` π_g(s) (or a function computing it only when needed),
    both deterministic actions in [−1, 1]. With no guide the γ branch falls to the policy.
    """
    current = np.asarray(current, dtype=np.float32)
    mode = paes_mode(float(rng.random()), alpha, gamma if guide is not None else 0.0)
    if mode == UNIFORM:
        a = rng.uniform(-1.0, 1.0, size=current.shape)
    elif mode == GUIDE:
        assert guide is not None
        g = np.asarray(guide() if callable(guide) else guide, dtype=np.float32)
        a = g + rng.normal(0.0, kappa * sigma, size=current.shape)
    else:
        a = current + rng.normal(0.0, sigma, size=current.shape)
    return np.clip(a, -1.0, 1.0).astype(np.float32), mode


# ---------------------------------------------------------------------------- the SB3 algorithm
class PaesDDPG(DDPG):
    """DDPG whose behaviour policy is PAES for its `stage` (or, with `paes=False`, the current
    policy plus a fixed Gaussian noise: the `no-paes` ablation).

    `schedule` holds every stage's α, σ, γ (the loop updates it after each epoch);
    `guide_actor` is the guiding policy π_g for this stage (a function of one observation,
    set by the loop; None: no guide, γ falls to the policy).
    """

    def __init__(self, *args: Any, stage: int = 0, paes: bool = True,
                 schedule: PaesSchedule | None = None, kappa: float = 0.5,
                 plain_sigma: float = 0.2, explore_seed: int = 0, **kwargs: Any) -> None:
        self.stage = int(stage)
        self.paes = paes
        self.schedule = schedule
        self.kappa = kappa
        self.plain_sigma = plain_sigma
        self.explore_rng = np.random.default_rng(explore_seed)
        self.mode_counts = {UNIFORM: 0, GUIDE: 0, POLICY: 0}
        self.guide_actor: Callable[[dict[str, np.ndarray]], np.ndarray] | None = None
        self.uniform_warmup = True
        """SB3's uniform actions before `learning_starts` (a fine-tuning start acts at once)."""
        super().__init__(*args, **kwargs)

    def _excluded_save_params(self) -> list[str]:
        # the guide is the loop's to set (another model's actor, or a snapshot it saves)
        return [*super()._excluded_save_params(), "guide_actor"]

    # ------------------------------------------------------------------ learning
    def train(self, gradient_steps: int, batch_size: int = 100) -> None:
        """DDPG's update as the HER paper's DDPG does it (openai/baselines `her`): the
        critic's target clipped to the value range of 0/−1 rewards, [−1/(1 − γ), 0], and an
        L2 penalty on the actor's pre-scaled actions (`action_l2`) beside −Q — without it the
        probe's push actor went bang-bang (every action at ±1) on a critic that was still
        flat. `extra_batch` / `extra_actor_loss` are the hooks `vgpa-demo` fills."""
        self.policy.set_training_mode(True)
        self._update_learning_rate([self.actor.optimizer, self.critic.optimizer])
        floor = -1.0 / (1.0 - self.gamma)
        for _ in range(gradient_steps):
            self._n_updates += 1
            b = self.training_batch(batch_size)
            with th.no_grad():
                nxt = b.next_observations
                next_q = th.cat(self.critic_target(nxt, self.actor_target(nxt)), dim=1)
                next_q, _ = th.min(next_q, dim=1, keepdim=True)
                target = (b.rewards + (1 - b.dones) * self.gamma * next_q).clamp(floor, 0.0)
            critic_loss = sum(F.mse_loss(q, target) for q in self.critic(b.observations,
                                                                          b.actions))
            self.critic.optimizer.zero_grad()
            critic_loss.backward()  # type: ignore[union-attr]
            self.critic.optimizer.step()

            pi = self.actor(b.observations)
            q_pi = self.critic.q1_forward(b.observations, pi)
            rl = (-q_pi).mean() + ACTION_L2 * pi.pow(2).mean()
            actor_loss = self.actor_loss(rl, b, pi, q_pi)
            self.actor.optimizer.zero_grad()
            actor_loss.backward()
            self.actor.optimizer.step()
            polyak_update(self.critic.parameters(), self.critic_target.parameters(), self.tau)
            polyak_update(self.actor.parameters(), self.actor_target.parameters(), self.tau)

    def training_batch(self, batch_size: int):
        """One mini-batch (HER's: real and relabelled transitions)."""
        return self.replay_buffer.sample(batch_size,  # type: ignore[union-attr]
                                         env=self._vec_normalize_env)

    def actor_loss(self, rl: th.Tensor, batch, pi: th.Tensor, q_pi: th.Tensor) -> th.Tensor:
        """The actor's loss from its RL part (−Q plus the action penalty)."""
        return rl

    def _sample_action(self, learning_starts: int, action_noise: Any = None,
                       n_envs: int = 1) -> tuple[np.ndarray, np.ndarray]:
        if self.uniform_warmup and self.num_timesteps < learning_starts:  # SB3's warm-up
            unscaled = np.array([self.action_space.sample() for _ in range(n_envs)])
            scaled = self.policy.scale_action(unscaled)
        else:
            assert self._last_obs is not None, "self._last_obs was not set"
            obs = self._last_obs
            scaled = np.stack([self.behaviour_action({k: v[i:i + 1] for k, v in obs.items()})
                               for i in range(n_envs)])
        return self.policy.unscale_action(scaled), scaled

    def actor_action(self, obs: dict[str, np.ndarray]) -> np.ndarray:
        """The deterministic actor on one observation (leading axis 1), in [−1, 1].

        The actor's own forward pass, not `predict()`: SB3's input checks and conversions
        cost ~10× the 2-layer MLP (measured 5 ms a call on the loaded machine). The action
        space is [−1, 1], so the actor's tanh output is already the env action.
        """
        with th.no_grad():
            x = {k: th.as_tensor(v, dtype=th.float32) for k, v in obs.items()}
            return self.actor(x).numpy().reshape(-1)

    def behaviour_action(self, obs: dict[str, np.ndarray]) -> np.ndarray:
        """One exploratory action for one observation (leading axis 1), in [−1, 1]."""
        current = self.actor_action(obs)
        if not self.paes or self.schedule is None:
            a = current + self.explore_rng.normal(0.0, self.plain_sigma, size=current.shape)
            self.mode_counts[POLICY] += 1
            return np.clip(a, -1.0, 1.0).astype(np.float32)
        j, sch = self.stage, self.schedule
        guide = ((lambda: self.guide_actor(obs))  # noqa: E731
                 if self.guide_actor is not None and sch.guide[j] is not None else None)
        a, mode = paes_action(self.explore_rng, current, guide, alpha=sch.alpha[j],
                              gamma=sch.gamma[j], sigma=sch.sigma[j], kappa=self.kappa)
        self.mode_counts[mode] += 1
        return a


def as_stage(obs: dict[str, np.ndarray], goal: np.ndarray, option_slice: slice,
             stage: int) -> dict[str, np.ndarray]:
    """The same observation (leading axis 1) asking for `stage`'s goal with its option flag:
    how another option's policy is asked to act here (the `other` guide)."""
    out = {k: v.copy() for k, v in obs.items()}
    out["desired_goal"][0] = goal
    flags = out["observation"][0, option_slice]
    flags[:] = 0.0
    flags[stage] = 1.0
    out["observation"][0, option_slice] = flags
    return out
