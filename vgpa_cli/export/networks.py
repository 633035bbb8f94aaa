"""The three networks of the greedy hierarchy as ONNX graphs that take what a robot has.

- `pi_high.onnx`: (observation [N, OBS_DIM], goal [N, 2]) → option_values [N, 2] (the mean
  of DIOL's two Q nets, Q(s, g^H, ·)) and option [N] (their argmax: 0 push, 1 grasp);
- `pi_push.onnx`, `pi_grasp.onnx`: (observation [N, OBS_DIM], desired_goal [N, GOAL_DIM]) →
  action [N, 5] in [−1, 1] (the deterministic actor: its tanh output is the env action).

Every input is in env units (metres, radians, m/s, as `OBS_LAYOUT` and the goal vector say):
the fixed input scales `OBS_SCALE`/`GOAL_SCALE` and the high level's choice of observation
slots (`HIGH_LEVEL_SLICES`) are inside the graphs, so one observation vector feeds all three
(docs/decisions/export.md). The modules exported are the very ones the torch controller
acts with (`load_hierarchy`'s), wrapped to take plain tensors; `compare` runs both on the
same random inputs through the torch controller's own path (`scale_obs`, `actor_action`,
`DIOL.values`), checks every output by numpy's `allclose` rule with float32's tolerances
(`ATOL`, `RTOL`) and the decision exactly: π^H's option, under the initiation sets, the same
on every input.
"""

from __future__ import annotations

import copy
import logging
import warnings
from collections.abc import Iterator
from contextlib import contextmanager
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import torch as th
from torch import nn

from vgpa_cli.policy.controller import HierarchicalController
from vgpa_cli.policy.observation import (
    GOAL_SCALE, HIGH_LEVEL_SLICES, OBS_SCALE, high_level_obs, scale_obs,
)
from vgpa_cli.envs import rewards as R
from vgpa_cli.policy.observation import OBS_DIM, OBS_LAYOUT, available_options
from vgpa_cli.policy.onnx_runtime import (  # the graphs' names are the runtime's format
    ACTION, DESIRED_GOAL, GOAL, HIGH, NETWORKS, OBSERVATION, OPTION, OPTION_VALUES, require,
    session,
)

HIGH_GOAL_DIM = 2
ACTION_DIM = 5
ATOL = 2.0 ** -16
"""onnxruntime may differ from torch by |a − b| ≤ ATOL + RTOL·|b| (numpy's `allclose`).
Both sum the same float32 products in their own order; a dot product of n terms rounds by
up to n·2⁻²⁴ of the sum of its terms' magnitudes, 2⁻¹⁶ (1.5e-5) for one 256-unit layer.
ATOL is that bound on outputs of order one (tanh actions; option values near zero, where
the sum cancels)."""
RTOL = 2.0 ** -13
"""… and RTOL (1.2e-4) the same bound relative to the output, taken over the three layers
and the two implementations rounding independently (8 × 2⁻¹⁶): option values reach a few
hundred, where 1e-5 absolute is below float32's own spacing (3e-5 at 256)."""
HIGH_STATE_INDEX = np.concatenate([np.arange(s.start, s.stop) for s in HIGH_LEVEL_SLICES])
"""The observation's indices that make the high level's state (`high_level_obs`)."""


class LowLevelPolicy(nn.Module):
    """π_o on unscaled inputs: the actor of `AsymmetricPolicy` fed the scaled observation and
    goal, as `scale_obs` would scale them."""

    def __init__(self, actor: nn.Module) -> None:
        super().__init__()
        self.actor = copy.deepcopy(actor).eval()
        self.register_buffer("obs_scale", th.as_tensor(OBS_SCALE, dtype=th.float32))
        self.register_buffer("goal_scale", th.as_tensor(GOAL_SCALE, dtype=th.float32))

    def forward(self, observation: th.Tensor, desired_goal: th.Tensor) -> th.Tensor:
        return self.actor({OBSERVATION: observation * self.obs_scale,
                           DESIRED_GOAL: desired_goal * self.goal_scale})


class OptionValues(nn.Module):
    """π^H on the unscaled observation: Q(s, g^H, ·) as the mean of DIOL's two online nets
    over (the high level's slots of the scaled observation, g^H), and its argmax."""

    def __init__(self, q1: nn.Module, q2: nn.Module) -> None:
        super().__init__()
        self.q1 = copy.deepcopy(q1).eval()
        self.q2 = copy.deepcopy(q2).eval()
        self.register_buffer("obs_scale", th.as_tensor(OBS_SCALE, dtype=th.float32))
        self.register_buffer("state_index", th.as_tensor(HIGH_STATE_INDEX, dtype=th.long))

    def forward(self, observation: th.Tensor, goal: th.Tensor) -> tuple[th.Tensor, th.Tensor]:
        state = (observation * self.obs_scale).index_select(1, self.state_index)
        x = th.cat([state, goal], dim=1)
        values = (self.q1(x) + self.q2(x)) / 2.0
        return values, th.argmax(values, dim=1)


def modules(controller: HierarchicalController) -> dict[str, nn.Module]:
    """The exportable module of each network of `controller` (by `NETWORKS` key)."""
    out: dict[str, nn.Module] = {HIGH: OptionValues(controller.high.q1, controller.high.q2)}
    for option, name in enumerate(R.OPTION_NAMES):
        out[name] = LowLevelPolicy(_sb3_model(controller, option).actor)
    return out


def _sb3_model(controller: HierarchicalController, option: int):
    """The SB3 model behind the controller's actor of `option` (a bound `actor_action`)."""
    model = getattr(controller.actors[option], "__self__", None)
    if model is None or not isinstance(getattr(model, "actor", None), nn.Module):
        raise TypeError(f"option {option}: the controller's actor is not an SB3 model's")
    return model


def signature(name: str) -> tuple[list[str], list[str], tuple[int, ...]]:
    """(input names, output names, input widths) of network `name`."""
    if name == HIGH:
        return [OBSERVATION, GOAL], [OPTION_VALUES, OPTION], (OBS_DIM, HIGH_GOAL_DIM)
    return [OBSERVATION, DESIRED_GOAL], [ACTION], (OBS_DIM, R.GOAL_DIM)


def export_networks(controller: HierarchicalController, out: Path) -> dict[str, Path]:
    """Write the three ONNX files into `out` (checked by `onnx.checker`); returns their
    paths by network."""
    onnx = require("onnx")
    require("onnxscript")  # what torch.onnx's exporter builds the graph with
    out.mkdir(parents=True, exist_ok=True)
    paths = {}
    for name, module in modules(controller).items():
        inputs, outputs, widths = signature(name)
        example = tuple(th.zeros(1, w) for w in widths)
        batch = th.export.Dim("batch")
        path = out / NETWORKS[name]
        with _quiet():
            th.onnx.export(module, example, str(path), dynamo=True, input_names=inputs,
                           output_names=outputs, dynamic_shapes=tuple({0: batch} for _ in inputs),
                           external_data=False, verbose=False)
        model = onnx.load(str(path))
        model.doc_string = (f"vgpa {name} network; inputs in env units (metres, radians), "
                            "input scales inside the graph: see interface.json")
        onnx.helper.set_model_props(model, {"vgpa.network": name,
                                            "vgpa.interface": "interface.json"})
        onnx.checker.check_model(model)
        onnx.save(model, str(path))
        paths[name] = path
    return paths


def random_inputs(n: int, seed: int = 0) -> dict[str, np.ndarray]:
    """`n` random inputs in env units: the network sees each slot uniform in ±2 of its scaled
    range, the presence and option flags 0 or 1, goals one-hot over the options."""
    rng = np.random.default_rng(seed)
    obs = (rng.uniform(-2.0, 2.0, (n, OBS_DIM)) / OBS_SCALE).astype(np.float32)
    flags = [OBS_LAYOUT["handled_present"].start,
             *range(OBS_LAYOUT["obstacles_minus_target"].start + 3,
                    OBS_LAYOUT["obstacles_minus_target"].stop, 4)]
    obs[:, flags] = rng.integers(0, 2, (n, len(flags)))
    opt = OBS_LAYOUT["option"]
    obs[:, opt] = np.eye(opt.stop - opt.start, dtype=np.float32)[rng.integers(0, 2, n)]
    goal = (rng.uniform(-2.0, 2.0, (n, R.GOAL_DIM)) / GOAL_SCALE).astype(np.float32)
    goal[:, R.I_OPTION] = np.eye(2, dtype=np.float32)[rng.integers(0, 2, n)]
    high_goal = np.eye(HIGH_GOAL_DIM, dtype=np.float32)[rng.integers(0, 2, n)]
    return {OBSERVATION: obs, DESIRED_GOAL: goal, GOAL: high_goal}


def torch_outputs(controller: HierarchicalController, inputs: dict[str, np.ndarray]
                  ) -> dict[str, np.ndarray]:
    """What the torch controller's networks give for the inputs, as one batch each, scaled
    and sliced by the controller's own functions (`scale_obs`, `high_level_obs`): option
    values as `DIOL.values` forms them, actions as `actor_action` does.

    One batch on both sides, because torch itself differs between a batch of one and a batch
    of many by float32 rounding (GEMV against GEMM: measured 2 ulps, 7.6e-6 at |Q| ≈ 34),
    which is no property of the export; the one-at-a-time path is the round trip's."""
    obs, goal, high_goal = inputs[OBSERVATION], inputs[DESIRED_GOAL], inputs[GOAL]
    scaled = scale_obs({"observation": obs, "desired_goal": goal,
                        "achieved_goal": np.zeros_like(goal)})
    x = th.as_tensor(np.concatenate([high_level_obs(scaled["observation"]), high_goal], axis=1))
    high = controller.high
    with th.no_grad():
        out = {HIGH: ((high.q1(x) + high.q2(x)) / 2.0).numpy()}
        feed = {k: th.as_tensor(v) for k, v in scaled.items()}
        for option, name in enumerate(R.OPTION_NAMES):
            out[name] = _sb3_model(controller, option).actor(feed).numpy()
    return out


def onnx_outputs(paths: dict[str, Path], inputs: dict[str, np.ndarray]) -> dict[str, np.ndarray]:
    """The ONNX graphs on the same inputs through onnxruntime, as one batch each; π^H's
    entry is its option values (its `option` output is checked to be their argmax)."""
    sessions = {name: session(path) for name, path in paths.items()}
    out = {}
    for name, sess in sessions.items():
        inames, _, _ = signature(name)
        feed = {k: inputs[k] for k in inames}
        result = sess.run(None, feed)
        if name == HIGH:
            values, option = result
            if not np.array_equal(option, np.argmax(values, axis=1)):
                raise RuntimeError("pi_high.onnx: its option output is not the argmax of its "
                                   "option values")
            out[name] = values
        else:
            out[name] = result[0]
    return out


@dataclass(frozen=True)
class Comparison:
    """onnxruntime against torch on the same check inputs (`compare`)."""

    inputs: int
    max_abs_error: dict[str, float]
    """max |onnxruntime − torch| per network."""
    allowance_used: dict[str, float]
    """max |a − b| / (ATOL + RTOL·|b|) per network: ≤ 1 passes."""
    same_option: int
    """Inputs on which π^H's option under the initiation sets is torch's."""
    initiation_sets: bool
    min_margin: float
    """The smallest gap between the two option values torch chose between (both available)."""

    @property
    def ok(self) -> bool:
        return (all(v <= 1.0 for v in self.allowance_used.values())
                and self.same_option == self.inputs)

    def failure(self) -> str:
        """What disagrees, in one line."""
        parts = [f"{name} {self.max_abs_error[name]:.2g} ({used:.1f}× the allowance)"
                 for name, used in self.allowance_used.items() if used > 1.0]
        if self.same_option != self.inputs:
            parts.append(f"π^H chose another option on {self.inputs - self.same_option} of "
                         f"{self.inputs} inputs")
        return (f"the ONNX export disagrees with torch beyond |a − b| ≤ {ATOL:.2g} + "
                f"{RTOL:.2g}·|b| on {self.inputs} random inputs: " + "; ".join(parts))

    def to_dict(self) -> dict[str, object]:
        return {"inputs": self.inputs, "atol": ATOL, "rtol": RTOL,
                "max_abs_error": self.max_abs_error, "allowance_used": self.allowance_used,
                "decision": {"same_option": self.same_option,
                             "initiation_sets": self.initiation_sets,
                             "min_margin": self.min_margin}}


def available(observation: np.ndarray, task=None) -> np.ndarray:
    """Per row, which options π^H may choose (`available_options` under `task`, for a policy
    trained with initiation sets; all when `task` is None)."""
    if task is None:
        return np.ones((len(observation), 2), bool)
    return np.stack([available_options(o, task) for o in observation]).astype(bool)


def compare(controller: HierarchicalController, paths: dict[str, Path], n: int = 1000,
            seed: int = 0, task=None) -> Comparison:
    """onnxruntime against torch on `n` random inputs (`random_inputs`): every output by the
    `allclose` rule, and π^H's option — the argmax of its values among the options available
    (under the initiation sets of `task`, if given) — exactly."""
    inputs = random_inputs(n, seed)
    ref, got = torch_outputs(controller, inputs), onnx_outputs(paths, inputs)
    errors = {name: float(np.max(np.abs(got[name] - ref[name]))) for name in paths}
    used = {name: float(np.max(np.abs(got[name] - ref[name])
                               / (ATOL + RTOL * np.abs(ref[name])))) for name in paths}
    avail = available(inputs[OBSERVATION], task)
    mine, theirs = (np.argmax(np.where(avail, v[HIGH], -np.inf), axis=1) for v in (ref, got))
    gaps = np.abs(ref[HIGH][:, 0] - ref[HIGH][:, 1])[avail.all(axis=1)]
    return Comparison(n, errors, used, int(np.sum(mine == theirs)), task is not None,
                      float(gaps.min()) if len(gaps) else float("nan"))


@contextmanager
def _quiet() -> Iterator[None]:
    """The exporter logs and warns about what does not concern an MLP (torchvision's ops,
    pytree deprecations); keep the command's output to its own lines."""
    logger = logging.getLogger("torch.onnx")
    level = logger.level
    logger.setLevel(logging.ERROR)
    try:
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")
            yield
    finally:
        logger.setLevel(level)
