"""The evaluation protocol (DESIGN §6): controllers, per-trial seeding, timing, the eval loop."""

from __future__ import annotations

from vgpa_cli.evaluation.protocol import Controller, TrialResult, evaluate, run_trial, trial_seed

__all__ = ["Controller", "TrialResult", "evaluate", "run_trial", "trial_seed"]
