"""What a `TrainConfig`'s values must satisfy, part by part: one-line `ConfigError`s naming
the setting by its part (`low.batch_size must be ≥ 1`), raised when the config is built."""

from __future__ import annotations

from typing import Any

from vgpa_cli.errors import ConfigError

FINETUNE_ARMS = ("ibrl", "rlpd", "ibrl-rlpd")
TEACHERS = ("scripted", "privileged")


def check_config(cfg: Any) -> None:
    r, lo, hi, vg, pa, cu, st = (cfg.run, cfg.low, cfg.high, cfg.vision_guidance, cfg.paes,
                                 cfg.curriculum, cfg.start)
    checks = [
        (r.epochs >= 1, "run.epochs must be ≥ 1"),
        (r.episodes_per_epoch >= 1, "run.episodes_per_epoch must be ≥ 1"),
        (r.max_steps >= 1, "run.max_steps must be ≥ 1"),
        (r.n_scenarios >= 1, "run.n_scenarios must be ≥ 1"),
        (r.validation_scenes >= 1, "run.validation_scenes must be ≥ 1"),
        (r.observer in ("noisy", "state"), "run.observer must be 'noisy' or 'state'"),
        (r.torch_threads >= 1, "run.torch_threads must be ≥ 1"),
        (lo.batch_size >= 1 and hi.batch_size >= 1, "low.batch_size and high.batch_size must "
                                                     "be ≥ 1"),
        (lo.update_ratio >= 0 and hi.update_ratio >= 0, "low.update_ratio and "
                                                         "high.update_ratio must be ≥ 0"),
        (0 < lo.gamma < 1 and 0 < hi.gamma < 1, "low.gamma and high.gamma must lie in (0, 1)"),
        (1 <= lo.demo_batch < lo.batch_size, "low.demo_batch must lie in [1, low.batch_size)"),
        (lo.push_cap >= 1 and lo.grasp_cap >= 1, "low.push_cap and low.grasp_cap must be ≥ 1"),
        (hi.returns in ("step", "option"), "high.returns must be 'step' or 'option'"),
        (hi.push_initiation in ("way", "roi"), "high.push_initiation must be 'way' or 'roi'"),
        (hi.margin >= 0, "high.margin must be ≥ 0"),
        (0 <= hi.separate_goal_prob <= 1, "high.separate_goal_prob must lie in [0, 1]"),
        (0 <= r.ema_beta < 1, "run.ema_beta must lie in [0, 1)"),
        (0 <= vg.alpha_min <= vg.alpha_max <= 1,
         "need 0 ≤ vision_guidance.alpha_min ≤ vision_guidance.alpha_max ≤ 1"),
        (0 < pa.c_alpha <= 1 and 0 < pa.c_sigma <= 1,
         "paes.c_alpha and paes.c_sigma must lie in (0, 1]"),
        (0 <= pa.gamma_min <= pa.gamma_max <= 1, "need 0 ≤ paes.gamma_min ≤ paes.gamma_max ≤ 1"),
        (pa.guide in ("best", "other", "none"), "paes.guide must be 'best', 'other' or 'none'"),
        (0 <= cu.share <= 1 and 0 <= cu.push <= 1 and 0 <= cu.midpush <= 1,
         "curriculum.share, push and midpush must lie in [0, 1]"),
    ]
    if st is not None:
        im, ft = st.imitation, st.finetune
        checks += [
            (im is None or im.teacher in TEACHERS,
             f"start.imitation.teacher must be one of {', '.join(TEACHERS)}"),
            (im is None or (im.iterations >= 1 and im.trials >= 1 and im.epochs >= 1
                            and im.final_epochs >= 0),
             "start.imitation.iterations, trials, epochs must be ≥ 1 (final_epochs ≥ 0)"),
            (im is None or im.dense_weight > 0, "start.imitation.dense_weight must be > 0"),
            (ft is None or ft.arm in FINETUNE_ARMS,
             f"start.finetune.arm must be one of {', '.join(FINETUNE_ARMS)}"),
            (ft is None or ft.trials >= 1, "start.finetune.trials must be ≥ 1"),
            (ft is None or im is not None, "start.finetune fine-tunes DAgger's push: it needs "
                                           "start.imitation"),
            (st.critic_pretrain_steps >= 0, "start.critic_pretrain_steps must be ≥ 0"),
        ]
    for ok, message in checks:
        if not ok:
            raise ConfigError(f"config: {message}")
    if r.randomize:
        from vgpa_cli.sim.shift import load_shift

        load_shift(r.randomize)  # a bad name or file: one line now, not mid-run
