"""Certifying scenarios with the oracle (docs/design.md §3): a fair suite is a solvable one.

For every trial start of a scene — the same trial seeds as the evaluation protocol, so the
same start jitter — the privileged oracle searches its plan family in a copy of that exact
world. The certificate records per trial whether some plan harvests, which plan (its
parameters) and how many rollouts the search took. `vgpa scenarios certify` writes it into
each scenario file; `vgpa scenarios gen` keeps only draws certified at every trial start.
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any

from vgpa_cli.teachers.oracle import ORACLE_VERSION, Planner
from vgpa_cli.config import WorldConfig
from vgpa_cli.evaluation.protocol import trial_seed
from vgpa_cli.scenarios.model import Scenario


class Certifier:
    """Callable: scenario → certificate. Holds one harvest env and one oracle planner."""

    def __init__(self, trials: int = 3, world_config: WorldConfig | None = None) -> None:
        if trials < 1:
            raise ValueError("certification needs at least one trial per scene")
        self.trials = int(trials)
        self.cfg = world_config or WorldConfig()
        self.env = None
        self.planner: Planner | None = None

    def __call__(self, scenario: Scenario) -> dict[str, Any]:
        from vgpa_cli.envs.harvest_env import StrawberryHarvestEnv
        from vgpa_cli.envs.observers import GroundTruth

        if self.env is None:
            self.env = StrawberryHarvestEnv(scenarios=[scenario], world_config=self.cfg,
                                            observer=GroundTruth())
            self.planner = Planner(self.cfg, self.env.max_steps)
        assert self.planner is not None
        trials = []
        for k in range(self.trials):
            self.env.reset(seed=trial_seed(scenario, k), options={"scenario": scenario})
            w = self.env.world
            trials.append(self.planner.search(w.scenario, w.fruit_cfg).certificate(k))
        return {"oracle": ORACLE_VERSION, "trials": trials}

    def close(self) -> None:
        if self.env is not None:
            self.env.close()
        if self.planner is not None:
            self.planner.close()


def certificate_summary(scenarios: Sequence[Scenario]) -> dict[str, dict[str, float]]:
    """Per level: scenes, scenes with a certificate, trial starts solved / certified, and the
    mean rollouts of the solved ones."""
    out: dict[str, dict[str, float]] = {}
    for s in scenarios:
        row = out.setdefault(s.level, {"scenes": 0, "certified": 0, "solved": 0, "trials": 0,
                                       "rollouts": 0.0})
        row["scenes"] += 1
        cert = s.certificate
        if not cert:
            continue
        row["certified"] += 1
        for t in cert["trials"]:
            row["trials"] += 1
            if t["solved"]:
                row["solved"] += 1
                row["rollouts"] += t["rollouts"]
    for row in out.values():
        row["rollouts"] = row["rollouts"] / row["solved"] if row["solved"] else float("nan")
    return out
