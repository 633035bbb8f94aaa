"""Epoch-end checkpoints under `runs/<run>/checkpoint/`: everything `--resume` needs.

- `low_model.zip` + `low_buffer.npz`: the SB3 model (with its PAES schedule and exploration
  RNG) and the filled part of its HER replay buffer (SB3 does not save the buffer with the
  model, and its `save_replay_buffer` pickles the whole preallocated arrays: 392 MB at every
  epoch end for the default preset's 1e6 slots);
- `diol.pt` + `diol_buffer.npz`: the two option-value nets, their targets, the optimiser and
  the high-level buffer;
- `state.json`: the loop's counters (epoch, episode, env steps, EMA of high success, wall time,
  first epochs reaching 90 %/97 %);
- `rng.pkl`: the loop's generator, the env's `np_random`, Python's, NumPy's and torch's.

A checkpoint is written beside the old one and swapped in by renames, so a kill while
writing leaves the previous one usable.
"""

from __future__ import annotations

import json
import pickle
import random
import shutil
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
import torch as th
from stable_baselines3.common.logger import Logger

from vgpa_cli.agents.paes import PaesDDPG
from vgpa_cli.agents.vision_guidance import ema
from vgpa_cli.training.build import Agent

CHECKPOINT = "checkpoint"


@dataclass
class LoopState:
    """Every counter of Algorithm 1 that a resume must continue."""

    epoch: int = 0
    """Epochs finished."""
    episode: int = 0
    """Episodes finished (the next episode's 0-based index in the run)."""
    env_steps: int = 0
    ema_high: float = 0.0
    """EMA(sr_h) of Eq. 3."""
    wall_time_s: float = 0.0
    """Training wall time so far (s), over all sessions of the run."""
    first_reached: dict[str, int | None] = field(default_factory=lambda: {"0.9": None,
                                                                          "0.97": None})
    """Episodes done when validation first reached 90 % / 97 % high-level success."""

    def close_epoch(self, epoch: int, high_success: float, ema_beta: float,
                    seconds: float) -> None:
        """The bookkeeping every training loop does after an epoch's validation: EMA(sr_h)
        for Eq. 3, the epoch and wall-time counters, and the first time 90 % / 97 % was met."""
        self.ema_high = ema(self.ema_high, high_success, ema_beta)
        self.epoch = epoch
        self.wall_time_s += seconds
        for level in ("0.9", "0.97"):
            if self.first_reached[level] is None and high_success >= float(level):
                self.first_reached[level] = self.episode


def checkpoint_dir(run_dir: Path) -> Path:
    return Path(run_dir) / CHECKPOINT


def has_checkpoint(run_dir: Path) -> bool:
    return (checkpoint_dir(run_dir) / "state.json").is_file()


def save_checkpoint(agent: Agent, state: LoopState, rng: np.random.Generator,
                    run_dir: Path) -> Path:
    final = checkpoint_dir(run_dir)
    new, old = final.with_name(CHECKPOINT + "-new"), final.with_name(CHECKPOINT + "-old")
    shutil.rmtree(new, ignore_errors=True)
    new.mkdir(parents=True)
    agent.low.save(new / "low_model.zip")
    save_her_buffer(agent.low.replay_buffer, new / "low_buffer.npz")
    agent.high.save(new)
    rngs = {"loop": rng.bit_generator.state,
            "env": agent.env.base.np_random.bit_generator.state,
            "python": random.getstate(), "numpy": np.random.get_state(),
            "torch": th.get_rng_state()}
    with open(new / "rng.pkl", "wb") as f:
        pickle.dump(rngs, f)
    (new / "state.json").write_text(json.dumps(asdict(state), indent=2) + "\n")
    if final.exists():
        shutil.rmtree(old, ignore_errors=True)
        final.rename(old)
    new.rename(final)
    shutil.rmtree(old, ignore_errors=True)
    return final


def load_checkpoint(agent: Agent, run_dir: Path) -> tuple[LoopState, np.random.Generator]:
    """Restore `agent` (built from the run's config) in place; returns the loop state and
    the loop's generator."""
    folder = checkpoint_dir(run_dir)
    low = PaesDDPG.load(folder / "low_model.zip", env=agent.vec_env, device="cpu")
    load_her_buffer(low.replay_buffer, folder / "low_buffer.npz")
    low.set_logger(Logger(folder=None, output_formats=[]))
    agent.low = low
    agent.high.load(folder)
    with open(folder / "rng.pkl", "rb") as f:
        rngs: dict[str, Any] = pickle.load(f)
    rng = np.random.default_rng()
    rng.bit_generator.state = rngs["loop"]
    agent.env.base.np_random.bit_generator.state = rngs["env"]
    random.setstate(rngs["python"])
    np.random.set_state(rngs["numpy"])
    th.set_rng_state(rngs["torch"])
    data = json.loads((folder / "state.json").read_text())
    return LoopState(**data), rng


_HER_FIELDS = ("actions", "rewards", "dones", "timeouts", "ep_start", "ep_length", "failed")


def save_her_buffer(buf, path: Path) -> None:
    """The filled slots of a (failure-aware) `HerReplayBuffer`, with HER's episode bounds."""
    n = buf.buffer_size if buf.full else buf.pos
    arrays = {f"obs.{k}": v[:n] for k, v in buf.observations.items()}
    arrays |= {f"next_obs.{k}": v[:n] for k, v in buf.next_observations.items()}
    arrays |= {f: getattr(buf, f)[:n] for f in _HER_FIELDS if hasattr(buf, f)}
    arrays["pos_full"] = np.array([buf.pos, int(buf.full)])
    arrays["current_ep_start"] = buf._current_ep_start  # noqa: SLF001 - HER's own bookkeeping
    np.savez(path, **arrays)


def load_her_buffer(buf, path: Path) -> None:
    """Refill a freshly built buffer of the same capacity from `save_her_buffer`'s file."""
    with np.load(path) as d:
        for name in d.files:
            kind, _, key = name.partition(".")
            if kind in ("obs", "next_obs"):
                target = buf.observations if kind == "obs" else buf.next_observations
                target[key][: len(d[name])] = d[name]
            elif name in _HER_FIELDS:
                getattr(buf, name)[: len(d[name])] = d[name]
        buf.pos, buf.full = int(d["pos_full"][0]), bool(d["pos_full"][1])
        buf._current_ep_start[:] = d["current_ep_start"]  # noqa: SLF001
