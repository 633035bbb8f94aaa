"""Issue 14: what makes a result trustworthy — no test data in training, one method record,
suites known by their content, runs that record their world, a loop-free training package."""

from __future__ import annotations

import json
from importlib import resources


def test_shipped_noise_model_is_fitted_on_the_training_split_only():
    """The default `noisy` training observer uses this file: nothing measured on the held-out
    test scenes may be in it, and the file must say what it was fitted on."""
    doc = json.loads((resources.files("vgpa_cli") / "data" / "noise_model.json").read_text())
    source = doc["source"]
    assert source["split"] == "train"
    assert source["suites"] and all(not s.rstrip("/").endswith("test") for s in source["suites"])
    assert "training split only" in source["note"]
