"""`low_actor = "per_option"`: one actor and critic per option, each trained only by its own
option's samples; it trains, checkpoints and resumes like the shared one."""

from __future__ import annotations

import numpy as np
import pytest
import torch as th

from vgpa_cli.agents.gated_policy import OptionGatedActor, OptionGatedCritic
from vgpa_cli.envs import rewards as R
from vgpa_cli.errors import ConfigError
from vgpa_cli.training.build import build_agent
from vgpa_cli.training.config import preset_config


@pytest.fixture(scope="module")
def agent():
    return build_agent(preset_config("smoke", low_actor="per_option"))


def _batch(agent, option: int, n: int = 8):
    rng = np.random.default_rng(option)
    space = agent.low.observation_space
    obs = {k: th.as_tensor(rng.normal(size=(n, *s.shape)), dtype=th.float32)
           for k, s in space.spaces.items()}
    obs["desired_goal"][:, :2] = 0.0
    obs["desired_goal"][:, option] = 1.0
    return obs


def _grads(module) -> list[float]:
    return [0.0 if p.grad is None else float(p.grad.abs().sum()) for p in module.parameters()]


@pytest.mark.parametrize("option", [R.PUSH, R.GRASP])
def test_a_sample_trains_only_its_own_options_nets(agent, option):
    actor, critic = agent.low.actor, agent.low.critic
    assert isinstance(actor, OptionGatedActor) and isinstance(critic, OptionGatedCritic)
    obs = _batch(agent, option)
    for m in (actor, critic):
        m.zero_grad(set_to_none=True)
    actor(obs).sum().backward()
    q = critic(obs, th.zeros(8, 5))[0]
    q.sum().backward()
    other = 1 - option
    assert sum(_grads(actor.mus[option])) > 0 and sum(_grads(actor.mus[other])) == 0
    assert sum(_grads(critic.option_q[0][option])) > 0
    assert sum(_grads(critic.option_q[0][other])) == 0
    # and the action is the own head's
    with th.no_grad():
        feats = actor.extract_features(obs, actor.features_extractor)
        assert th.allclose(actor(obs), actor.mus[option](feats))


def test_bad_low_actor_is_a_config_error():
    with pytest.raises(ConfigError, match="low_actor"):
        preset_config("smoke", low_actor="two")


def test_per_option_smoke_run_resumes(tmp_path):
    from vgpa_cli.training.algorithm1 import train_vgpa
    from vgpa_cli.training.checkpoint import load_checkpoint

    class Sink:
        def episode(self, *a): pass
        def epoch(self, *a): pass

    cfg = preset_config("smoke", low_actor="per_option", epochs=1)
    state = train_vgpa(cfg, tmp_path, Sink())
    assert state.epoch == 1
    fresh = build_agent(cfg)
    load_checkpoint(tmp_path, fresh.env_rng, fresh.load_parts)
    assert isinstance(fresh.low.actor, OptionGatedActor)
    obs = _batch(fresh, R.PUSH, n=1)
    with th.no_grad():
        a = fresh.low.actor(obs)
    assert a.shape == (1, 5) and th.all(a.abs() <= 1)
