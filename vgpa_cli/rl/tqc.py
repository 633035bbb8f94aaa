"""TQC with HER (Kuznetsov et al. 2020; sb3-contrib's `TQC`), its update compiled: SAC's
stochastic step (`rl.sac.stochastic_step`) with quantile critics, the target's pooled
quantiles sorted and the top `top_quantiles_to_drop_per_net` of each critic dropped.

rl-zoo3 trains it with HER on FetchPush and PandaPush for 10⁶ steps (batch 2048, 3 × 512,
γ 0.95, lr 1e-3, τ 0.05: `RL_ZOO_PUSH`); the ladder runs it at those settings and at DDPG's
nets and γ.
"""

from __future__ import annotations

from sb3_contrib import TQC

from vgpa_cli.rl.sac import CompiledStochastic

RL_ZOO_PUSH = {"learning_rate": 1e-3, "batch_size": 2048, "tau": 0.05, "gamma": 0.95,
               "net_arch": (512, 512, 512), "n_critics": 2, "n_sampled_goal": 4}
"""rl-zoo3's `hyperparams/tqc.yml` for FetchPush-v1 / PandaPush-v3."""


class CompiledTQC(CompiledStochastic, TQC):
    """sb3-contrib's TQC, its update compiled."""

    def stochastic_options(self) -> dict:
        return {"quantiles": int(self.critic.n_quantiles),
                "drop": int(self.top_quantiles_to_drop_per_net)}


LADDER = {"learning_rate": 1e-3, "batch_size": 256, "tau": 0.05, "gamma": 0.95,
          "net_arch": (256, 256), "n_critics": 2, "n_sampled_goal": 4}
"""The push bench's and the ladder's first `tqc`: rl-zoo3's settings, its nets and batch cut to
256 × 256 and 256 for the 2-core budgets of issue 20."""


def build_tqc(cfg, vec_env, settings: dict | None = None) -> CompiledTQC:
    """TQC + HER (sb3-contrib's `MultiInputPolicy`: its actor reads every key, the achieved
    goal included — the perceived one under the state observer the bench trains on) on the
    push's option env, with `settings` (`LADDER` by default, `RL_ZOO_PUSH` the field's)."""
    from vgpa_cli.rl import sb3_adapter as sb3
    from vgpa_cli.rl.her import HerBuffer

    s = {**LADDER, **(settings or {})}
    model = CompiledTQC(
        "MultiInputPolicy", vec_env, learning_rate=s["learning_rate"],
        buffer_size=cfg.low.buffer_size, learning_starts=cfg.low.learning_starts,
        batch_size=s["batch_size"], tau=s["tau"], gamma=s["gamma"],
        replay_buffer_class=HerBuffer,
        replay_buffer_kwargs=dict(n_sampled_goal=s["n_sampled_goal"],
                                  goal_selection_strategy="future"),
        policy_kwargs=dict(net_arch=list(s["net_arch"]), n_critics=s["n_critics"]),
        seed=cfg.seed, verbose=0, device="cpu")
    return sb3.silence(model)
