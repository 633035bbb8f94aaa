"""The exported hierarchy run from its folder alone, as a robot controller would run it.

`OnnxPolicy` reads `interface.json` and the ONNX files of an export folder and nothing of
vgpa's constants: the observation's slots, the goal vectors, the option caps and the
termination tests all come from the document. `OnnxController` is the same greedy loop as
`HierarchicalController` (the evaluation protocol's `begin_trial`/`act`) on top of it, so
`run_trial` can drive it through the env: the round trip of the export's tests. The one
thing it takes from the env is what a robot's own perception would give it: the observation
vector (rebuilt after an option starts, when the pushed obstacle is chosen).

The graphs' file and tensor names are this module's (the export writes them from here). It
imports numpy and onnxruntime, never torch, stable-baselines3, PyBullet or the simulator: a
robot can load it alone.
"""

from __future__ import annotations

import json
import math
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from vgpa_cli.errors import VgpaError
from vgpa_cli.policy.controller import OptionRecord
from vgpa_cli.policy.observation import OPTION_NAMES

INTERFACE_FILE = "interface.json"
HIGH = "high"
NETWORKS = {HIGH: "pi_high.onnx", **{name: f"pi_{name}.onnx" for name in OPTION_NAMES}}
"""The file of each network: π^H, then π_push and π_grasp by option name."""
OBSERVATION, DESIRED_GOAL, GOAL = "observation", "desired_goal", "goal"
ACTION, OPTION_VALUES, OPTION = "action", "option_values", "option"
EPS = 1e-12
"""Slack on every bound, as the env's own tests have (floating-point equality at a bound)."""


class OnnxPolicy:
    """π^H, π_push and π_grasp in onnxruntime, with the interface's tests."""

    def __init__(self, folder: Path) -> None:
        self.folder = Path(folder)
        self.interface: dict[str, Any] = json.loads((self.folder / INTERFACE_FILE).read_text())
        doc = self.interface
        self.sessions = {name: session(self.folder / net["file"])
                         for name, net in doc["networks"].items()}
        self.slots = {s["name"]: slice(s["start"], s["stop"]) for s in doc["observation"]["slots"]}
        self.options = {int(o["index"]): o for o in doc["options"]}
        self.ask = np.asarray(doc["high_level"]["ask"], dtype=np.float32)

    def choose(self, observation: np.ndarray) -> int:
        """π^H's option for the harvest goal (`high_level.ask`), among the available ones
        when the interface states initiation sets (`high_level.initiation`)."""
        values, option = self.sessions[HIGH].run(None, {
            OBSERVATION: _row(observation), GOAL: self.ask[None]})
        avail = self.available(observation)
        if avail is None:
            return int(option[0])
        return int(np.argmax(np.where(avail, values[0], -np.inf)))

    def available(self, observation: np.ndarray) -> np.ndarray | None:
        """Which options' initiation sets hold (`high_level.initiation`; None: all)."""
        spec = self.interface["high_level"].get("initiation")
        if spec is None:
            return None
        names = {int(o["index"]): o["name"] for o in self.interface["options"]}
        return np.array([_initiation_holds(spec[names[i]], observation, self.slots)
                         for i in sorted(names)], dtype=bool)

    def with_option(self, observation: np.ndarray, option: int) -> np.ndarray:
        """The observation with its `option` slot set to `option`'s one-hot."""
        out = np.array(observation, dtype=np.float32)
        flags = np.zeros(self.slots["option"].stop - self.slots["option"].start, np.float32)
        flags[option] = 1.0
        out[self.slots["option"]] = flags
        return out

    def action(self, option: int, observation: np.ndarray) -> np.ndarray:
        """π_option's action in [−1, 1] for one observation."""
        o = self.options[option]
        (action,) = self.sessions[o["name"]].run(None, {
            OBSERVATION: _row(self.with_option(observation, option)),
            DESIRED_GOAL: np.asarray(o["desired_goal"], dtype=np.float32)[None]})
        return action[0]

    def reached(self, option: int, observation: np.ndarray) -> bool:
        """The option's termination test on the observation (`option_reached`)."""
        return option_reached(self.interface, option, observation, self.slots)

    def cap(self, option: int) -> int:
        return int(self.options[option]["cap_steps"])


@dataclass
class OnnxController:
    """`Controller` of `vgpa_cli.evaluation.protocol` on an export folder: the greedy
    hierarchy of `HierarchicalController`, every decision made by the ONNX files and the
    interface's tests."""

    policy: OnnxPolicy
    name: str = "vgpa-onnx"
    options: list[OptionRecord] = field(default_factory=list)

    @classmethod
    def from_folder(cls, folder: Path, name: str = "vgpa-onnx") -> OnnxController:
        return cls(OnnxPolicy(folder), name)

    def begin_trial(self, env) -> None:
        self.options = []

    def act(self, env, obs: dict[str, np.ndarray]) -> np.ndarray:
        p = self.policy
        cur = self.options[-1] if self.options else None
        if cur is not None:
            cur.reached = p.reached(cur.option, obs["observation"])
        if cur is None or cur.reached or cur.steps >= p.cap(cur.option):
            option = p.choose(obs["observation"])
            env.set_option(option)  # the robot's perception picks the obstacle to push
            obs = env.current_observation()
            cur = OptionRecord(option, "onnx")
            self.options.append(cur)
        cur.steps += 1
        return p.action(cur.option, obs["observation"])


def option_reached(interface: dict[str, Any], option: int, observation: np.ndarray,
                   slots: dict[str, slice] | None = None) -> bool:
    """`interface`'s termination test of `option` on one observation vector: every
    condition of `options[option].termination.all` holds."""
    if slots is None:
        slots = {s["name"]: slice(s["start"], s["stop"])
                 for s in interface["observation"]["slots"]}
    (spec,) = [o for o in interface["options"] if int(o["index"]) == int(option)]
    obs = np.asarray(observation, dtype=np.float64)
    return all(_holds(c, obs, slots) for c in spec["termination"]["all"])


def _initiation_holds(spec: dict[str, Any], observation: np.ndarray,
                      slots: dict[str, slice]) -> bool:
    """One option's initiation test of `high_level.initiation` on an observation vector."""
    if spec.get("always"):
        return True
    way = spec["any_obstacle"]
    v = np.asarray(observation, dtype=np.float64)[slots[way["slot"]]]
    for k in range(int(way["count"])):
        o = v[k * way["stride"]: (k + 1) * way["stride"]]
        if (o[way["present_component"]] > 0.5
                and math.hypot(o[0], o[1]) < way["horizontal_norm_max"]
                and way["dz_min"] <= o[2] <= way["dz_max"]):
            return True
    return False


def _holds(cond: dict[str, Any], obs: np.ndarray, slots: dict[str, slice]) -> bool:
    if "requires" in cond and obs[slots[cond["requires"]]][0] != 1.0:
        return False
    v = obs[slots[cond["slot"]]]
    measure = cond["measure"]
    if measure == "abs_x":
        q = abs(v[0])
    elif measure == "horizontal_norm":
        q = math.hypot(v[0], v[1])
    elif measure == "norm":
        q = float(np.sqrt(np.sum(v * v)))
    elif measure == "tilt":
        q = math.acos(max(-1.0, min(1.0, math.cos(v[0]) * math.cos(v[1]))))
    elif measure in ("along", "across_abs"):  # in the horizontal frame toward another slot
        u = obs[slots[cond["toward"]]]
        n = math.hypot(u[0], u[1])
        ux, uy = (u[0] / n, u[1] / n) if n > 1e-9 else (1.0, 0.0)
        q = v[0] * ux + v[1] * uy if measure == "along" else abs(-v[0] * uy + v[1] * ux)
    else:
        raise ValueError(f"unknown measure '{measure}' in {INTERFACE_FILE}")
    return q <= cond["max"] + EPS and ("min" not in cond or q >= cond["min"] - EPS)


def session(path: Path):
    """An onnxruntime CPU session on one of the files."""
    ort = require("onnxruntime")
    options = ort.SessionOptions()
    options.intra_op_num_threads = 1  # the machine's two cores are shared
    options.log_severity_level = 3
    return ort.InferenceSession(str(path), options, providers=["CPUExecutionProvider"])


def require(module: str):
    """`module` imported, or the one-line error naming the extra that installs it."""
    try:
        return __import__(module)
    except ImportError:
        raise VgpaError(f"vgpa export needs {module}: pip install -e '.[export]'") from None


def _row(x: np.ndarray) -> np.ndarray:
    return np.asarray(x, dtype=np.float32).reshape(1, -1)
