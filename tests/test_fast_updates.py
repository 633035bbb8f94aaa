"""Issue 36: every compiled update (`vgpa_cli.rl.fast`) is the update it replaced.

Each learner is built twice from one seed (identical weights); one takes n compiled steps on
a batch sampled from its own buffer, the other the eager-torch reference
(tests/reference_updates.py) on the same batch with the same noise; every parameter and
Adam moment must agree within float tolerance. Also: the torch modules are the state (a
change made in torch is what the next compiled step starts from), and a run's updates are
the same run twice.
"""

from __future__ import annotations

import copy

import numpy as np
import pytest
import torch as th
from stable_baselines3.common.vec_env import DummyVecEnv

import vgpa_cli  # noqa: F401
from tests import reference_updates as ref
from tests.conftest import beneath_obstacle, make_scenario
from vgpa_cli.envs import rewards as R
from vgpa_cli.methods.vgpa.build import build_low, schedule_for
from vgpa_cli.rl.fast import unpack
from vgpa_cli.rl.jaxrt import jax
from vgpa_cli.training.build import make_option_env
from vgpa_cli.training.config import preset_config

th.set_num_threads(1)
ATOL = 2e-5
"""float32: an Adam step divides by √v, which amplifies last-bit differences of tiny
gradients; 2e-5 is far below any step the updates take here (≥ 1e-3 of lr · 1)."""
N_STEPS, ROWS = 4, 32


@pytest.fixture(scope="module")
def cfg():
    return preset_config("smoke", low={"learning_starts": 0, "batch_size": ROWS})


@pytest.fixture(scope="module")
def vec_env(cfg):
    env = make_option_env(cfg, [make_scenario([beneath_obstacle()])])
    env.reset(seed=0)
    return DummyVecEnv([lambda: env])


def fill(model, episodes: int = 6, length: int = 12, seed: int = 0) -> None:
    """Random episodes into the model's HER buffer (observations from its space)."""
    rng = np.random.default_rng(seed)
    space = model.observation_space
    for _ in range(episodes):
        for t in range(length):
            obs = {k: rng.uniform(-1, 1, (1, *s.shape)).astype(np.float32)
                   for k, s in space.spaces.items()}
            nxt = {k: rng.uniform(-1, 1, (1, *s.shape)).astype(np.float32)
                   for k, s in space.spaces.items()}
            a = rng.uniform(-1, 1, (1, model.action_space.shape[0])).astype(np.float32)
            model.replay_buffer.add(obs, nxt, a, np.array([rng.choice([-1.0, 0.0])]),
                                    np.array([t == length - 1]), [{}])


def twins(make):
    """Two models built alike (their weights equal), the first with a filled buffer."""
    a, b = make(), make()
    fill(a)
    pa, pb = ref.params(a), ref.params(b)
    assert all(np.array_equal(pa[k], pb[k]) for k in pa)
    return a, b


def assert_same(a, b, atol: float = ATOL) -> None:
    pa, pb = ref.params(a), ref.params(b)
    assert pa.keys() == pb.keys()
    worst = max(((float(np.abs(pa[k] - pb[k]).max()), k) for k in pa), default=(0.0, ""))
    assert worst[0] <= atol, worst


def moved(model, before: dict) -> float:
    after = ref.params(model)
    return max(float(np.abs(after[k] - before[k]).max()) for k in before)


def fixed_batch(model, rows: int = ROWS):
    """The model's next batches, fixed (packed, as it trains on them), and as the
    reference's dict."""
    batch = model.training_batches(N_STEPS, rows)
    model.training_batches = lambda n, b: batch  # type: ignore[method-assign]
    return unpack(model.replay_buffer.columns, batch["packed"])


def keys_at(model, n: int):
    """The per-step keys the compiled loop splits from the model's update key."""
    key = model.compiled(ROWS).key
    out = []
    for _ in range(n):
        key, k_noise, k_rl, k_il = jax().random.split(key, 4)
        out.append((k_noise, k_rl, k_il))
    return out


# ---------------------------------------------------------------------------- DDPG, TD3
def test_ddpg_is_the_her_papers_update(cfg, vec_env):
    a, b = twins(lambda: build_low(cfg, vec_env, R.PUSH, schedule_for(cfg, [0.0, 0.0])))
    batch = fixed_batch(a)
    before = ref.params(a)
    a.train(N_STEPS, ROWS)
    ref.dpg(b, batch, N_STEPS, action_l2=1.0)
    assert moved(a, before) > 1e-4  # it learnt something
    assert_same(a, b)
    assert a._n_updates == N_STEPS


def test_td3_delays_the_actor_and_smooths_the_target(cfg, vec_env):
    from vgpa_cli.rl.td3 import NOISE_CLIP, TARGET_NOISE, PaesTD3

    a, b = twins(lambda: build_low(cfg, vec_env, R.PUSH, schedule_for(cfg, [0.0, 0.0]), PaesTD3))
    assert len(a.critic.q_networks) == 2
    batch = fixed_batch(a)
    noise = [np.clip(TARGET_NOISE * np.asarray(jax().random.normal(k[0], (ROWS, 5))),
                     -NOISE_CLIP, NOISE_CLIP) for k in keys_at(a, N_STEPS)]
    a.train(N_STEPS, ROWS)
    ref.dpg(b, batch, N_STEPS, action_l2=1.0, policy_delay=2, noise=noise)
    assert_same(a, b)


def test_ddpg_with_demonstrations_keeps_the_q_filtered_cloning(cfg, vec_env, tmp_path):
    from vgpa_cli.methods.imitation.demo import DemoBuffer, DemoDDPG

    def make():
        m = build_low(cfg, vec_env, R.PUSH, schedule_for(cfg, [0.0, 0.0]), DemoDDPG,
                      demo_batch=8)
        rng = np.random.default_rng(5)
        space = m.observation_space
        obs = {k: rng.uniform(-1, 1, (40, *s.shape)).astype(np.float32)
               for k, s in space.spaces.items()}
        m.demos = DemoBuffer(obs, copy.deepcopy(obs), rng.uniform(-1, 1, (40, 5)).astype(
            np.float32), np.full(40, -1.0, np.float32))
        m.demo_rng = np.random.default_rng(3)
        return m

    a, b = twins(make)
    batch = fixed_batch(a)
    assert batch["actions"].shape[1] == ROWS
    np.testing.assert_array_equal(batch["dones"][:, -8:], 0.0)  # demonstrations: never done
    a.train(N_STEPS, ROWS)
    kept = ref.dpg(b, batch, N_STEPS, action_l2=1.0, demo_rows=8, bc=True)
    assert_same(a, b)
    assert a.bc_stats[1] == N_STEPS and a.bc_stats[0] == pytest.approx(sum(kept), abs=1e-6)


# ---------------------------------------------------------------------------- fine-tuning
def _finetune(cfg, vec_env, ibrl: bool, rlpd: bool, residual: bool, anchor: float):
    from vgpa_cli.rl.her import HerBuffer
    from vgpa_cli.rl.ibrl import FineTuneDDPG, FineTunePolicy

    def make():
        m = FineTuneDDPG(
            FineTunePolicy, vec_env, learning_rate=1e-3, buffer_size=1000, learning_starts=0,
            batch_size=ROWS, tau=0.05, gamma=0.98, replay_buffer_class=HerBuffer,
            replay_buffer_kwargs=dict(n_sampled_goal=4, goal_selection_strategy="future"),
            policy_kwargs=dict(net_arch=[16, 16], layer_norm=rlpd, n_critics=5 if rlpd else 2),
            seed=0, device="cpu", critic_warmup=0, anchor=anchor)
        start = copy.deepcopy(m.actor.state_dict())
        for v in start.values():
            v.add_(0.01)
        m.start_from(start, ibrl=ibrl, residual=residual)
        return m
    return twins(make)


@pytest.mark.parametrize("ibrl,rlpd,residual,anchor", [
    (True, False, False, 2.5),     # vgpa-ibrl's push
    (False, True, False, 2.5),     # the RLPD ensemble from a start
    (True, True, False, 0.0),      # both, no anchor
    (False, False, True, 2.5),     # the residual
])
def test_the_fine_tuning_update_is_its_torch_reference(cfg, vec_env, ibrl, rlpd, residual,
                                                       anchor):
    a, b = _finetune(cfg, vec_env, ibrl, rlpd, residual, anchor)
    batch = fixed_batch(a)
    keys = keys_at(a, N_STEPS)
    pairs = ([np.array(jax().random.permutation(k[1], 5))[:2] for k in keys] if rlpd
             else None)
    ibrl_pairs = ([np.array(jax().random.permutation(k[2], 5))[:2] for k in keys] if rlpd
                  else None)
    a.train(N_STEPS, ROWS)
    for group in b.actor.optimizer.param_groups:  # the actor's own learning rate
        group["lr"] = b.actor_lr
    ref.dpg(b, batch, N_STEPS, action_l2=0.0, q_pi="mean", pairs=pairs, ibrl_pairs=ibrl_pairs,
            il_actor=b.il_actor, start_actor=b.start_actor, anchor=anchor)
    assert_same(a, b)


def test_a_critic_in_warm_up_leaves_the_actor_alone(cfg, vec_env):
    a, _ = _finetune(cfg, vec_env, True, False, False, 2.5)
    a.critic_warmup = 10**9
    actor = copy.deepcopy(a.actor.state_dict())
    a.train(N_STEPS, ROWS)
    assert all(th.equal(v, a.actor.state_dict()[k]) for k, v in actor.items())


# ---------------------------------------------------------------------------- SAC, TQC
def _stochastic_batches(a, n):
    packed = a.replay_buffer.sample_steps(n, ROWS)
    a.replay_buffer.sample_steps = lambda n_, b_: packed
    batch = unpack(a.replay_buffer.columns, packed["packed"])
    from vgpa_cli.rl.sac import noises

    key = a.compiled().key
    eps1, eps2, pairs = [], [], []
    for _ in range(n):
        e1, e2, k3, key = noises(key, (ROWS, 5))
        eps1.append(e1)
        eps2.append(e2)
        pairs.append(k3)
    return batch, eps1, eps2, pairs


def test_sac_with_the_rlpd_ensemble_is_sb3s_update(cfg, vec_env):
    from vgpa_cli.rl.rlpd import CRITICS, build_sac_rlpd

    small = cfg.replace(low={"buffer_size": 1000})
    a, b = twins(lambda: build_sac_rlpd(small, vec_env))
    batch, eps1, eps2, keys = _stochastic_batches(a, N_STEPS)
    pairs = [np.asarray(jax().random.permutation(k, CRITICS))[:2] for k in keys]
    a.train(N_STEPS, ROWS)
    ref.stochastic(b, batch, N_STEPS, eps1, eps2, pairs=pairs)
    assert_same(a, b)


def test_tqc_is_sb3_contribs_update(cfg, vec_env):
    pytest.importorskip("sb3_contrib")
    from vgpa_cli.rl.her import HerBuffer
    from vgpa_cli.rl.tqc import CompiledTQC

    def make():
        return CompiledTQC("MultiInputPolicy", vec_env, learning_rate=1e-3, buffer_size=1000,
                           learning_starts=0, batch_size=ROWS, tau=0.05, gamma=0.95,
                           replay_buffer_class=HerBuffer,
                           replay_buffer_kwargs=dict(n_sampled_goal=4,
                                                     goal_selection_strategy="future"),
                           policy_kwargs=dict(net_arch=[16, 16], n_critics=2), seed=0,
                           device="cpu")
    a, b = twins(make)
    batch, eps1, eps2, _ = _stochastic_batches(a, N_STEPS)
    a.train(N_STEPS, ROWS)
    ref.stochastic(b, batch, N_STEPS, eps1, eps2, quantiles=True,
                   drop=b.top_quantiles_to_drop_per_net)
    assert_same(a, b)


# ---------------------------------------------------------------------------- DIOL, BC
@pytest.mark.parametrize("margin", [0.0, 0.8])
def test_diol_is_its_torch_update(margin):
    from vgpa_cli.methods.vgpa.diol import DIOL

    a, b = (DIOL(obs_dim=6, hidden=(16, 16), gamma=0.95, batch_size=ROWS, seed=0,
                 margin=margin) for _ in range(2))
    rng = np.random.default_rng(0)
    for t in range(200):
        a.store(rng.normal(size=6), np.eye(2)[t % 2], t % 2, -float(t % 3 == 0),
                rng.normal(size=6), ended=bool(t % 4 == 0), done=bool(t % 7 == 0),
                discount=0.95 ** (1 + t % 3), next_avail=[1.0, float(t % 5 > 0)],
                guided=bool(t % 3 == 0), avail=[1.0, float(t % 2 == 0 or t % 5 > 0)])
    packed = a.buffer.sample_steps(N_STEPS, ROWS, np.random.default_rng(1))
    a.buffer.sample_steps = lambda n, rows, rng_: packed
    a.train(N_STEPS)
    batch = {k: v[..., 0] if v.shape[-1] == 1 and k not in ("obs", "next_obs", "goal") else v
             for k, v in unpack(a.buffer.columns, packed["packed"]).items()}
    ref.diol(b, batch, N_STEPS)
    for name in ("q1", "q2", "q1_target", "q2_target"):
        for x, y in zip(getattr(a, name).parameters(), getattr(b, name).parameters()):
            np.testing.assert_allclose(x.detach().numpy(), y.detach().numpy(), atol=ATOL)


@pytest.mark.parametrize("cosine", [False, True])
def test_behaviour_cloning_is_its_torch_fit(cfg, vec_env, cosine):
    from vgpa_cli.methods.imitation.bc import LabelSet, bc_fit

    a, b = twins(lambda: build_low(cfg, vec_env, R.PUSH, schedule_for(cfg, [0.0, 0.0])))
    rng = np.random.default_rng(0)
    labels = LabelSet()
    for _ in range(70):  # 70 labels: two full batches of 32 and a short one of 6
        obs = {k: rng.uniform(-1, 1, s.shape).astype(np.float32)
               for k, s in a.observation_space.spaces.items()}
        labels.add(make_scenario(), obs, rng.uniform(-1, 1, 5), rng.uniform(-1, 1, 5), obs,
                   -1.0, False)
    data = labels.arrays()
    x = np.concatenate([data["obs.observation"], data["obs.desired_goal"]], axis=1)
    # the fit draws its epochs' orders from its generator: the reference takes the same
    gen = np.random.default_rng(9)
    orders = [gen.permutation(70) for _ in range(3)]
    bc_fit(a, labels, epochs=3, batch_size=ROWS, lr=1e-3, rng=np.random.default_rng(9),
           cosine=cosine)
    ref.bc(b, x, data["actions"], orders, lr=1e-3, batch_size=ROWS, cosine=cosine)
    for x_, y_ in zip(a.actor.mu.parameters(), b.actor.mu.parameters()):
        np.testing.assert_allclose(x_.detach().numpy(), y_.detach().numpy(), atol=ATOL)
    for x_, y_ in zip(a.actor.parameters(), a.actor_target.parameters()):
        assert th.equal(x_, y_)  # the target copied after the fit


# ---------------------------------------------------------------------------- torch is the state
def test_a_change_made_in_torch_is_what_the_next_compiled_step_starts_from(cfg, vec_env):
    a, b = twins(lambda: build_low(cfg, vec_env, R.PUSH, schedule_for(cfg, [0.0, 0.0])))
    fill(b)
    batch = fixed_batch(a)
    a.train(1, ROWS)  # the compiled state is cached now ...
    start = copy.deepcopy(b.actor.state_dict())
    a.actor.load_state_dict(start)      # ... and torch changes under it
    a.actor_target.load_state_dict(start)
    b.critic.load_state_dict(a.critic.state_dict())
    b.critic_target.load_state_dict(a.critic_target.state_dict())
    # deep copies: torch's `load_state_dict` keeps Adam's `step` tensors by reference
    b.actor.optimizer.load_state_dict(copy.deepcopy(a.actor.optimizer.state_dict()))
    b.critic.optimizer.load_state_dict(copy.deepcopy(a.critic.optimizer.state_dict()))
    a.train(N_STEPS, ROWS)
    ref.dpg(b, batch, N_STEPS, action_l2=1.0)
    assert_same(a, b)


def test_a_compiled_run_is_the_same_run_twice(cfg, vec_env):
    a, b = (build_low(cfg, vec_env, R.PUSH, schedule_for(cfg, [0.0, 0.0])) for _ in range(2))
    for m in (a, b):
        fill(m)
        for _ in range(3):
            m.train(5, ROWS)
    pa, pb = ref.params(a), ref.params(b)
    assert all(np.array_equal(pa[k], pb[k]) for k in pa)


@pytest.mark.parametrize("td3", [False, True])
def test_a_call_drawn_in_two_halves_is_the_same_update(cfg, vec_env, td3):
    """From `rl.fast.OVERLAP` steps on, a call draws its second half while the first
    computes; the steps, the delayed actor's schedule and the noise run on as in one loop."""
    from vgpa_cli.rl.fast import FIRST, OVERLAP
    from vgpa_cli.rl.td3 import NOISE_CLIP, TARGET_NOISE, PaesTD3

    n = OVERLAP + 3
    cls = PaesTD3 if td3 else None
    a, b = twins(lambda: build_low(cfg, vec_env, R.PUSH, schedule_for(cfg, [0.0, 0.0]),
                                   *([cls] if cls else [])))
    whole = a.training_batches(n, ROWS)
    drawn = []

    def draw(k, rows):
        start = sum(drawn)
        drawn.append(k)
        return {"packed": whole["packed"][start:start + k]}
    a.training_batches = draw  # type: ignore[method-assign]
    noise = [np.clip(TARGET_NOISE * np.asarray(jax().random.normal(k[0], (ROWS, 5))),
                     -NOISE_CLIP, NOISE_CLIP) for k in keys_at(a, n)] if td3 else None
    a.train(n, ROWS)
    assert drawn == [FIRST, n - FIRST]
    ref.dpg(b, unpack(a.replay_buffer.columns, whole["packed"]), n, action_l2=1.0,
            policy_delay=2 if td3 else 1, noise=noise)
    assert_same(a, b)
