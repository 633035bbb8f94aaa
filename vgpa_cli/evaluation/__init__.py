"""The evaluation protocol (docs/design.md §6): per-trial seeding, the eval loop, comparisons,
certification, shifts, the true-world measurement. Imports `training/`'s registry and
`teachers/` and below."""

from __future__ import annotations

from vgpa_cli.evaluation.protocol import Controller, TrialResult, evaluate, run_trial, trial_seed

__all__ = ["Controller", "TrialResult", "evaluate", "run_trial", "trial_seed"]
