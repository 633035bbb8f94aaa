"""Epoch-end checkpoints under `runs/<run>/checkpoint/`: everything `--resume` needs, written
once for every method.

A checkpoint folder holds
- the method's own parts, written by the `save_parts(folder)` it passes (VGPA: the SB3 low
  level with its HER buffer and DIOL with its buffer; flat: the SB3 model; HAC: its nets and
  two buffers) and read back by its `load_parts(folder)`;
- `state.json`: the loop's counters (`LoopState`);
- `rng.pkl`: the loop's generator, the env's `np_random`, Python's, NumPy's and torch's, so
  a resumed run draws exactly what the uninterrupted one would have.

A checkpoint is written beside the old one and swapped in by renames, so a kill while
writing leaves the previous one usable.
"""

from __future__ import annotations

import json
import pickle
import random
import shutil
from collections.abc import Callable
from dataclasses import asdict
from pathlib import Path
from typing import Any

import numpy as np
import torch as th

from vgpa_cli.training.contract import LoopState

CHECKPOINT = "checkpoint"


def checkpoint_dir(run_dir: Path) -> Path:
    return Path(run_dir) / CHECKPOINT


def has_checkpoint(run_dir: Path) -> bool:
    return (checkpoint_dir(run_dir) / "state.json").is_file()


def saved_epoch(run_dir: Path) -> int:
    """The epoch the run's checkpoint was written after (0: none yet)."""
    if not has_checkpoint(run_dir):
        return 0
    return int(json.loads((checkpoint_dir(run_dir) / "state.json").read_text())["epoch"])


def capture_rngs(loop: np.random.Generator, env: np.random.Generator) -> dict[str, Any]:
    """Every random stream a training run draws from."""
    return {"loop": loop.bit_generator.state, "env": env.bit_generator.state,
            "python": random.getstate(), "numpy": np.random.get_state(),
            "torch": th.get_rng_state()}


def restore_rngs(saved: dict[str, Any], env: np.random.Generator) -> np.random.Generator:
    """Put back `capture_rngs`' streams (the env's in place); returns the loop's generator."""
    loop = np.random.default_rng()
    loop.bit_generator.state = saved["loop"]
    env.bit_generator.state = saved["env"]
    random.setstate(saved["python"])
    np.random.set_state(saved["numpy"])
    th.set_rng_state(saved["torch"])
    return loop


def save_checkpoint(run_dir: Path, state: LoopState, rng: np.random.Generator,
                    env_rng: np.random.Generator, save_parts: Callable[[Path], None]) -> Path:
    """Write the method's parts, the counters and every RNG into a new folder, then swap it
    in for the old checkpoint by renames."""
    final = checkpoint_dir(run_dir)
    new, old = final.with_name(CHECKPOINT + "-new"), final.with_name(CHECKPOINT + "-old")
    shutil.rmtree(new, ignore_errors=True)
    new.mkdir(parents=True)
    save_parts(new)
    with open(new / "rng.pkl", "wb") as f:
        pickle.dump(capture_rngs(rng, env_rng), f)
    (new / "state.json").write_text(json.dumps(asdict(state), indent=2) + "\n")
    if final.exists():
        shutil.rmtree(old, ignore_errors=True)
        final.rename(old)
    new.rename(final)
    shutil.rmtree(old, ignore_errors=True)
    return final


def load_checkpoint(run_dir: Path, env_rng: np.random.Generator,
                    load_parts: Callable[[Path], None]) -> tuple[LoopState, np.random.Generator]:
    """Restore a run from its checkpoint: the method's parts (in place, by `load_parts`),
    every RNG, the counters. Returns the loop state and the loop's generator."""
    folder = checkpoint_dir(run_dir)
    load_parts(folder)
    with open(folder / "rng.pkl", "rb") as f:
        rng = restore_rngs(pickle.load(f), env_rng)
    return LoopState(**json.loads((folder / "state.json").read_text())), rng
