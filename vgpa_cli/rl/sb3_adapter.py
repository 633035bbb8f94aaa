"""The one adapter between our own training loops and stable-baselines3's internals.

SB3's off-policy algorithms are built to run their own `learn()`; Algorithm 1 and the flat
baseline drive them step by step instead (docs/design.md §9). That needs a few members SB3 keeps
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


# ---------------------------------------------------------------------------- a copy that acts
def acting_state(model: OffPolicyAlgorithm, sent: dict) -> dict:
    """What a forked copy of `model` needs to act as it acts now (a loop's twin,
    `evaluation.parallel.Twin`): its policy's weights — only when they changed since the
    last call for the same `sent` record — its step count (SB3's warm-up), and PAES's
    schedule where it has one."""
    versions = tuple(p._version for p in model.policy.parameters())
    changed = sent.get(id(model)) != versions
    sent[id(model)] = versions
    weights = None
    if changed:  # acting reads the actor (and IBRL's choice the critic), never a target
        weights = {k: v for k, v in model.policy.state_dict().items()
                   if not k.startswith(("actor_target.", "critic_target."))}
    return {"policy": weights,
            "num_timesteps": model.num_timesteps,
            "uniform_warmup": getattr(model, "uniform_warmup", None),
            "schedule": getattr(model, "schedule", None)}


def load_acting_state(model: OffPolicyAlgorithm, state: dict) -> None:
    """`acting_state` of the model this one is a copy of."""
    if state["policy"] is not None:
        model.policy.load_state_dict(state["policy"], strict=False)
    model.num_timesteps = state["num_timesteps"]
    if state["uniform_warmup"] is not None:
        model.uniform_warmup = state["uniform_warmup"]
    if state["schedule"] is not None:
        model.schedule = state["schedule"]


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


def save_her_buffer(buf, path: Path) -> None:
    """A `HerBuffer`'s rows into its part's row files (`vgpa_cli.rowfile`: only what changed
    since the last save), and into `path` the count, the ring's state and its generator."""
    from vgpa_cli.rowfile import RowLog, write_rows

    previous = getattr(buf, "row_log", None)
    arrays = {"packed": buf.packed[:, 0], "ep_start": buf.ep_start[:, 0],
              "ep_length": buf.ep_length[:, 0]}
    # the running episode's rows get their lengths when it ends: written again next time
    settled = int(buf._current_ep_start[0])  # noqa: SLF001 - HER's bookkeeping
    # a full ring also zeroes the lengths of the old episodes it overwrites, rows beyond its
    # position: written whole then (a ring of 10^6 transitions wraps rarely)
    keep = isinstance(previous, RowLog) and not buf.full
    log = write_rows(Path(path).parent, arrays, previous if keep else None,
                     pos=int(buf.pos), full=bool(buf.full), written=buf.written,
                     settled=settled if not buf.full and settled <= buf.pos else None)
    buf.row_log = log
    np.savez(path, log=np.array(log.to_json()), columns=np.array(json.dumps(buf.columns)),
             current_ep_start=buf._current_ep_start,  # noqa: SLF001
             rng_state=np.array(json.dumps(buf.rng.bit_generator.state)))


def _load_whole(buf, d) -> None:
    for name in d.files:
        kind, _, key = name.partition(".")
        if kind in ("obs", "next_obs"):
            target = buf.observations if kind == "obs" else buf.next_observations
            target[key][: len(d[name])] = d[name]
        elif name in ("actions", "rewards", "dones", "timeouts", "ep_start", "ep_length"):
            getattr(buf, name)[: len(d[name])] = d[name]
    buf.pos, buf.full = int(d["pos_full"][0]), bool(d["pos_full"][1])
    buf.written = buf.buffer_size if buf.full else buf.pos
    buf._current_ep_start[:] = d["current_ep_start"]  # noqa: SLF001
    if "rng_state" in d.files:
        buf.rng.bit_generator.state = json.loads(str(d["rng_state"]))


def load_her_buffer(buf, path: Path) -> None:
    """Refill a freshly built buffer of the same capacity from `save_her_buffer`'s files."""
    from vgpa_cli.rowfile import RowLog, read_rows

    with np.load(path) as d:
        if "log" not in d.files:  # a whole buffer, saved before issue 36's row files
            _load_whole(buf, d)
            return
        log = RowLog.from_json(str(d["log"]))
        if json.loads(str(d["columns"])) != json.loads(json.dumps(buf.columns)):
            raise ValueError(f"{path}: saved with another transition layout")
        rows = read_rows(Path(path).parent, log)
        n = log.rows
        buf.packed[:n, 0] = rows["packed"]
        buf.ep_start[:n, 0] = rows["ep_start"]
        buf.ep_length[:n, 0] = rows["ep_length"]
        buf.pos, buf.full, buf.written = log.pos, log.full, log.written
        buf._current_ep_start[:] = d["current_ep_start"]  # noqa: SLF001
        buf.rng.bit_generator.state = json.loads(str(d["rng_state"]))
    buf.row_log = log
