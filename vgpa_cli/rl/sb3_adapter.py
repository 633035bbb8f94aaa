"""The one adapter between our own training loops and stable-baselines3's internals.

SB3's off-policy algorithms are built to run their own `learn()`; Algorithm 1 and the flat
baseline drive them step by step instead (DESIGN §9). That needs a few members SB3 keeps
private — `_last_obs` and `_sample_action` (the behaviour policy, with SB3's warm-up), HER's
`_compute_episode_length` and `_current_ep_start` (its episode bounds) — and this module is
the only place outside an SB3 subclass that touches them. If SB3 renames one, this file is
what changes. (Subclasses override SB3's extension points in their own modules:
`PaesDDPG._sample_action`, `FailureAwareHerBuffer`'s sample getters.)

Also here, once for every method that trains an SB3 model: persisting the model with the
filled part of its HER buffer (SB3 does not save the buffer with the model, and its
`save_replay_buffer` pickles the whole preallocated arrays: 392 MB at every epoch end for
1e6 slots), loading only the actor for evaluation, and the actor-only file a shipped
policy keeps (`save_actor_only`).
"""

from __future__ import annotations

import io
import json
import math
import zipfile
from pathlib import Path
from typing import Any

import numpy as np
import torch as th
from stable_baselines3.common.buffers import DictReplayBuffer
from stable_baselines3.common.logger import Logger
from stable_baselines3.common.off_policy_algorithm import OffPolicyAlgorithm
from stable_baselines3.common.save_util import load_from_zip_file

from vgpa_cli.legacy import old_module_names
from vgpa_cli.rl.her import HerBuffer


def batch(obs: dict[str, np.ndarray]) -> dict[str, np.ndarray]:
    """One observation with SB3's leading n_envs axis."""
    return {k: np.asarray(v, dtype=np.float32)[None] for k, v in obs.items()}


def silence(model: OffPolicyAlgorithm) -> OffPolicyAlgorithm:
    """A logger that writes nothing: our loops record their own rows. `train()` needs one."""
    model.set_logger(Logger(folder=None, output_formats=[]))
    return model


# ---------------------------------------------------------------------------- acting, storing
def behaviour_action(model: OffPolicyAlgorithm, obs: dict[str, np.ndarray],
                     learning_starts: int) -> tuple[np.ndarray, np.ndarray]:
    """The model's exploring action for one observation: (env action (act_dim,), buffer
    action (1, act_dim) in [−1, 1]) — SB3's uniform warm-up before `learning_starts`, then
    the model's own behaviour policy (PAES for `PaesDDPG`)."""
    model._last_obs = batch(obs)  # noqa: SLF001 - the input _sample_action reads
    action, buffer_action = model._sample_action(learning_starts)  # noqa: SLF001
    return action[0], buffer_action


def store_transition(model: OffPolicyAlgorithm, obs: dict[str, np.ndarray],
                     next_obs: dict[str, np.ndarray], buffer_action: np.ndarray,
                     reward: float, done: bool, info: dict[str, Any]) -> None:
    """Count one env step and put its transition into the model's (HER) replay buffer;
    `done` ends the buffer's episode, `info["TimeLimit.truncated"]` makes it bootstrap."""
    model.num_timesteps += 1
    model.replay_buffer.add(batch(obs), batch(next_obs), buffer_action,  # type: ignore[union-attr]
                            np.array([reward], np.float32), np.array([done]), [info])


def close_her_episode(buffer) -> None:
    """Mark the last stored transition as an episode end (a time-limit truncation: it
    bootstraps), so HER can sample a segment that was cut short."""
    pos = (buffer.pos - 1) % buffer.buffer_size
    buffer.dones[pos] = 1.0
    buffer.timeouts[pos] = 1.0
    buffer._compute_episode_length(0)  # noqa: SLF001 - HER's bookkeeping of episode bounds


def train_after_episode(model: OffPolicyAlgorithm, env_steps: int, update_ratio: float,
                        batch_size: int, learning_starts: int) -> None:
    """⌈env_steps · update_ratio⌉ gradient steps once the warm-up is over (Algorithm 1's
    line 24; the flat baseline's update after each trial), compiled (`rl.fast`)."""
    if model.num_timesteps >= learning_starts:
        n = math.ceil(env_steps * update_ratio)
        if n > 0:
            model.train(gradient_steps=n, batch_size=batch_size)


# ---------------------------------------------------------------------------- persistence
MODEL_FILE, BUFFER_FILE = "low_model.zip", "low_buffer.npz"


def save_model(model: OffPolicyAlgorithm, folder: Path) -> None:
    """The model (`low_model.zip`: weights, optimisers, the subclass's own attributes) and
    the filled part of its HER buffer (`low_buffer.npz`) into `folder`."""
    model.save(Path(folder) / MODEL_FILE)
    save_her_buffer(model.replay_buffer, Path(folder) / BUFFER_FILE)


def load_model(cls: type[OffPolicyAlgorithm], folder: Path, vec_env) -> OffPolicyAlgorithm:
    """`save_model`'s model, on `vec_env` (HER needs its env), with its buffer refilled (a
    file saved with SB3's own `HerReplayBuffer` gets the vectorised `rl.her.HerBuffer`)."""
    with old_module_names():  # a file written before issue 30 names the old modules
        model = cls.load(Path(folder) / MODEL_FILE, env=vec_env, device="cpu",
                         custom_objects={"replay_buffer_class": HerBuffer})
    load_her_buffer(model.replay_buffer, Path(folder) / BUFFER_FILE)
    return silence(model)


_ACTING = {"buffer_size": 1, "replay_buffer_class": DictReplayBuffer, "replay_buffer_kwargs": {}}
"""What a model loaded for acting replaces: a one-slot plain buffer instead of HER's."""
_ACTOR_PREFIX = "actor."
"""The policy's state-dict keys of the actor (not `actor_target.`, not the critics)."""


def save_actor_only(src: Path, dst: Path) -> None:
    """Copy `save_model`'s `low_model.zip` without what acting does not read: the critics,
    both target nets and the optimisers go, the actor's weights and SB3's `data` (spaces,
    policy class and kwargs) stay. `load_actor` reads the result."""
    with zipfile.ZipFile(src) as z:
        params = th.load(io.BytesIO(z.read("policy.pth")), map_location="cpu",
                         weights_only=True)
        actor = {k: v for k, v in params.items() if k.startswith(_ACTOR_PREFIX)}
        if not actor:
            raise ValueError(f"{src}: no actor weights in policy.pth")
        buf = io.BytesIO()
        th.save(actor, buf)
        with zipfile.ZipFile(dst, "w", zipfile.ZIP_DEFLATED) as out:
            for name in ("data", "_stable_baselines3_version", "system_info.txt"):
                if name in z.namelist():
                    out.writestr(name, z.read(name))
            out.writestr("policy.pth", buf.getvalue())


def is_actor_only(path: Path) -> bool:
    """Whether `path` is `save_actor_only`'s file (no optimiser state in it)."""
    with zipfile.ZipFile(path) as z:
        return not any(n.endswith(".optimizer.pth") for n in z.namelist())


def load_actor(cls: type[OffPolicyAlgorithm], path: Path) -> OffPolicyAlgorithm:
    """A saved model for acting only: no env, and a one-slot plain buffer instead of HER's
    million slots (evaluation needs the actor, not the replay data). Reads `save_model`'s
    full file and `save_actor_only`'s stripped one; of the latter only the actor is set (the
    critics keep their initial weights: such a model acts, it does not train)."""
    if not is_actor_only(path):
        with old_module_names():
            return cls.load(path, device="cpu", custom_objects=_ACTING)
    # SB3's own `load` insists on every state dict; this is its recipe with the actor only.
    with old_module_names():
        data, params, _ = load_from_zip_file(path, device="cpu", custom_objects=_ACTING)
    data.get("policy_kwargs", {}).pop("device", None)
    model = cls(policy=data["policy_class"], env=None, device="cpu",
                _init_setup_model=False)  # type: ignore[call-arg]
    model.__dict__.update(data)
    model._setup_model()  # noqa: SLF001 - SB3's load does the same
    result = model.policy.load_state_dict(params["policy"], strict=False)
    wrong = result.unexpected_keys + [k for k in result.missing_keys
                                      if k.startswith(_ACTOR_PREFIX)]
    if wrong:
        raise ValueError(f"{path}: not an actor of this policy (keys {wrong[:3]})")
    return model


_HER_FIELDS = ("actions", "rewards", "dones", "timeouts", "ep_start", "ep_length", "failed")


def save_her_buffer(buf, path: Path) -> None:
    """The filled slots of a (failure-aware) `HerReplayBuffer`, with HER's episode bounds."""
    n = buf.buffer_size if buf.full else buf.pos
    arrays = {f"obs.{k}": v[:n] for k, v in buf.observations.items()}
    arrays |= {f"next_obs.{k}": v[:n] for k, v in buf.next_observations.items()}
    arrays |= {f: getattr(buf, f)[:n] for f in _HER_FIELDS if hasattr(buf, f)}
    arrays["pos_full"] = np.array([buf.pos, int(buf.full)])
    arrays["current_ep_start"] = buf._current_ep_start  # noqa: SLF001 - HER's bookkeeping
    if isinstance(buf, HerBuffer):  # its sampler's generator, for an exact resume
        arrays["rng_state"] = np.array(json.dumps(buf.rng.bit_generator.state))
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
        if "rng_state" in d.files and isinstance(buf, HerBuffer):
            buf.rng.bit_generator.state = json.loads(str(d["rng_state"]))
