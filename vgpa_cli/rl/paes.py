"""PAES — the progressive adaptive exploration strategy (paper Sec. III-C, Eqs. 4–6).

A stage j is an option (0 push, 1 grasp). Per stage the behaviour policy mixes three ways of
acting (Eq. 4): a uniform random action with probability α_j, the guiding policy of the highest
mastered stage g plus N(0, (κσ_j)²) with probability γ_j, and the current policy plus
N(0, σ_j²) otherwise. After every epoch the schedule follows the smoothed per-stage success S:
α_j = c_α(1 − S[j]), σ_j = c_σ(1 − S[j]) (Eq. 5) and γ_j = clip(c_g(S[g] − S[j])₊, γ_min,
γ_max) (Eq. 6), γ_j = 0 while no other stage is mastered.

With one policy per option (docs/design.md §5) "a policy learned from a previously mastered stage" has
to be decided (`guide`, docs/decisions/agent.md): `best` (the default) — the stage's own policy as it
was when its smoothed success last peaked, once that peak reached mastery, so S[g] is that
peak and a stage that regresses is pulled back to what it could do; `other` — the literal
reading, the highest mastered *other* option's policy asked for this stage's goal (the push
guided by the grasp: measured to make the push rise like a grasp); `none` — γ = 0.
The behaviour policy of `rl.ddpg.PaesDDPG` (one per stage) is `paes_action` on this schedule.
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from dataclasses import asdict, dataclass, field
from typing import Any

import numpy as np

UNIFORM, GUIDE, POLICY = "uniform", "guide", "policy"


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
