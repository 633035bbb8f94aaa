"""One exploring training trial of a push learner, the same wherever it runs.

A fine-tuning arm rolls its training trials out in workers (`evaluation.parallel`): each
trial draws its exploration from its own generators, keyed by its seed (PAES's noise, SB3's
uniform warm-up, a stochastic actor's sampling), returns its transitions and what its
behaviour counted, and leaves the model — its generators included — as it found it, so one
process and two give the same trials and the same updates.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np
import torch as th

from vgpa_cli.policy.observation import scale_obs
from vgpa_cli.rl import sb3_adapter as sb3
from vgpa_cli.scenarios.model import Scenario
from vgpa_cli.teachers.bench_trial import PushStep, push_trial

EXPLORE_STREAM = 0x4558
"""A training trial's exploration draws come from its own generator (its seed, this stream)."""


@dataclass
class Explored:
    """One exploring training trial's push steps, scaled as the networks see them
    (obs, next obs, action, reward, option over, truncated), and what its behaviour counted."""

    steps: list[tuple] = field(default_factory=list)
    modes: dict[str, int] = field(default_factory=dict)
    il_share: tuple[int, int] = (0, 0)
    touched: bool = False
    """Whether the cup touched an obstacle in the trial (the world's contact watch)."""

    def add_counts(self, model) -> None:
        """The trial's counts into the model's own (wherever the trial ran)."""
        for mode, n in self.modes.items():
            model.mode_counts[mode] += n
        if hasattr(model, "il_share"):
            model.il_share[0] += self.il_share[0]
            model.il_share[1] += self.il_share[1]


def explore(bench, model, scenario: Scenario, seed: int,
            max_push_steps: int | None = None) -> Explored:
    """One training trial of the model's behaviour policy, its exploration drawn from the
    trial's own generators (keyed by its seed: the same trial in any worker); the model is
    left as it was — its transitions and counts come back in the result. `max_push_steps`:
    what is left of an env-step budget (`push_trial`)."""
    kept = (getattr(model, "explore_rng", None), model.action_space.np_random,
            th.get_rng_state())
    model.explore_rng = np.random.default_rng([seed, EXPLORE_STREAM])
    model.action_space.seed(seed)  # SB3's uniform warm-up
    th.manual_seed(seed)  # a stochastic actor's own sampling (TQC)
    modes0 = dict(getattr(model, "mode_counts", {}))
    il0 = tuple(getattr(model, "il_share", (0, 0)))
    out = Explored()

    def behave(obs):
        return sb3.behaviour_action(model, scale_obs(obs), bench.cfg.low.learning_starts)[0]

    def keep(ps: PushStep) -> None:
        out.steps.append((scale_obs(ps.obs), scale_obs(ps.next_obs), ps.action, ps.reward,
                          ps.option_over, not bool(ps.info["harvest_success"])))

    push_trial(bench.env, scenario, seed, behave, swallow=False, on_push_step=keep,
               max_push_steps=max_push_steps)
    world = bench.env.world
    out.touched = any(world.monitor.max_contact.get(f.uid, 0.0) > 0.0 for f in world.fruits[1:])
    if hasattr(model, "mode_counts"):
        out.modes = {m: model.mode_counts[m] - modes0.get(m, 0) for m in model.mode_counts}
        model.mode_counts.update(modes0)
    if hasattr(model, "il_share"):
        out.il_share = (model.il_share[0] - il0[0], model.il_share[1] - il0[1])
        model.il_share[:] = list(il0)
    # the generators as they were: in this process as in a worker, the trial changes nothing
    model.explore_rng, model.action_space._np_random = kept[0], kept[1]
    th.set_rng_state(kept[2])
    return out
