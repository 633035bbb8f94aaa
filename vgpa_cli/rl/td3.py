"""TD3 + HER + PAES: DDPG's learner with TD3's pessimistic critic (Fujimoto et al. 2018).

`PaesTD3` is `rl.ddpg.PaesDDPG` — the same nets, γ, exploration (PAES), clipped target and
action penalty — with the three changes of TD3 and nothing else, so that a comparison of
the two isolates the critic (issue 38's ladder): two critics whose smaller target value is
bootstrapped, the target action smoothed by clipped Gaussian noise (σ 0.2, clip 0.5), and
the actor and both targets updated every second critic update (SB3's TD3 defaults).
"""

from __future__ import annotations

from typing import Any

from vgpa_cli.rl.ddpg import PaesDDPG

POLICY_DELAY = 2
TARGET_NOISE = 0.2
NOISE_CLIP = 0.5


class PaesTD3(PaesDDPG):
    """`PaesDDPG` with TD3's critic (module doc); built with `n_critics=2`."""

    def __init__(self, *args: Any, policy_kwargs: dict | None = None, **kwargs: Any) -> None:
        super().__init__(*args, policy_kwargs={"n_critics": 2, **(policy_kwargs or {})},
                         **kwargs)

    def dpg_options(self, batch_size: int) -> dict:
        return {**super().dpg_options(batch_size), "policy_delay": POLICY_DELAY,
                "target_noise": TARGET_NOISE, "noise_clip": NOISE_CLIP}
