"""`vgpa export`: a trained VGPA hierarchy as a folder a robot controller can use.

    pi_high.onnx, pi_push.onnx, pi_grasp.onnx   the networks (`export.networks`)
    interface.json                              inputs, action, rate, caps, termination tests
                                                (`export.interface`, schema-validated)
    README.md                                   how a controller calls them, step by step

The source is a run's checkpoint (`policy_of_run`) or the shipped policy
(`methods.vgpa.pretrained.load_pretrained`). The export checks itself before it writes the
interface: onnxruntime against the torch controller on `CHECK_INPUTS` random inputs, every
output within numpy's `allclose` rule at float32's tolerances (`networks.ATOL`, `RTOL`) and
π^H's option under the initiation sets the same on every input (`networks.compare`); an
export that disagrees is a one-line error.
"""

from __future__ import annotations

import json
from dataclasses import dataclass
from importlib import metadata
from pathlib import Path
from typing import Any

import jsonschema

from vgpa_cli.methods.vgpa.loaders import load_vgpa_controller
from vgpa_cli.methods.vgpa.pretrained import TrainedPolicy
from vgpa_cli.config import WorldConfig
from vgpa_cli.errors import VgpaError
from vgpa_cli.export import interface as I
from vgpa_cli.export import networks as N
from vgpa_cli.policy.onnx_runtime import INTERFACE_FILE
from vgpa_cli.training.methods import METHODS, code

CHECK_INPUTS = 1000
README_FILE = "README.md"
EXPORTABLE = tuple(n for n, m in METHODS.items()
                   if m.kind == "trained" and code(n).loader is load_vgpa_controller)
"""The methods whose runs are the VGPA hierarchy (π^H over π_push, π_grasp)."""


@dataclass(frozen=True)
class ExportResult:
    folder: Path
    files: dict[str, Path]
    """Every file written, by network name, plus `interface` and `readme`."""
    check: N.Comparison
    """onnxruntime against torch on the check inputs."""


def policy_of_run(record: Any) -> TrainedPolicy:
    """The trained hierarchy of a run (a `RunRecord`): its last epoch-end checkpoint, its
    config and world. One-line errors for a method that is not VGPA's hierarchy and for a
    run without a finished epoch."""
    if record.method not in EXPORTABLE:
        raise VgpaError(f"run {record.id} is method '{record.method}': only VGPA's "
                        f"hierarchy is exportable "
                        f"({', '.join(EXPORTABLE)}); hac's sub-goal levels and flat's single "
                        "policy have no option interface")
    policy = TrainedPolicy(
        folder=Path(record.run_dir) / "checkpoint", config=record.config,
        world=WorldConfig.from_dict(record.world_config), meta=run_meta(record),
        what=f"run {record.id}")
    missing = policy.missing()
    if missing:
        raise VgpaError(f"run {record.id} has no trained policy to export (missing "
                        f"{policy.folder / missing[0]}: no epoch finished yet)")
    return policy


def run_meta(record: Any) -> dict[str, Any]:
    """Where a run's policy came from (`meta.json` of a shipped one, `policy` of the
    interface)."""
    return {"run": record.name, "run_id": record.id, "method": record.method,
            "preset": record.preset, "seed": record.seed, "code_version": record.code_version,
            "epochs_done": record.epochs_done, "env_steps": record.env_steps}


def export_policy(policy: TrainedPolicy, out: Path, check_inputs: int = CHECK_INPUTS
                  ) -> ExportResult:
    """Write the export folder of `policy` into `out` (created; its own files replaced)."""
    controller = policy.controller()
    out = Path(out)
    paths = N.export_networks(controller, out)
    check = N.compare(controller, paths, n=check_inputs,
                      task=policy.world.task if policy.settings.high.initiation_sets else None)
    if not check.ok:
        raise VgpaError(f"{policy.what}: {check.failure()} (no interface.json written)")
    doc = I.build_interface(policy, check, _versions())
    try:
        I.validate_interface(doc)
    except jsonschema.ValidationError as e:  # e.g. a hand-made meta.json without a run name
        where = "/".join(str(p) for p in e.absolute_path) or "the document"
        raise VgpaError(f"{policy.what}: its interface.json would break the schema at "
                        f"{where}: {e.message}") from None
    (out / INTERFACE_FILE).write_text(json.dumps(doc, indent=2, ensure_ascii=False) + "\n")
    (out / README_FILE).write_text(readme(doc))
    files = {**paths, "interface": out / INTERFACE_FILE, "readme": out / README_FILE}
    return ExportResult(folder=out, files=files, check=check)


def _versions() -> dict[str, str]:
    out = {}
    for dist in ("vgpa", "torch", "onnx", "onnxruntime"):
        try:
            out[dist] = metadata.version(dist)
        except metadata.PackageNotFoundError:
            pass
    return out


def readme(doc: dict[str, Any]) -> str:
    """The export folder's README: the control loop in the interface's own numbers."""
    ctl, act, net = doc["control"], doc["action"]["limits"], doc["networks"]
    push, grasp = sorted(doc["options"], key=lambda o: o["index"])
    src, ver = doc["policy"], doc["verification"]
    err, used = ver["max_abs_error"], ver["allowance_used"]
    obs_dim, goal_dim = doc["observation"]["dim"], doc["goal"]["dim"]
    slots = "\n".join(
        f"| {_span(s['start'], s['stop'])} | `{s['name']}` | {s['unit']} | {s['frame']} |"
        for s in doc["observation"]["slots"])
    initiation = doc["high_level"].get("initiation")
    choose = ("run the option in its `option` output" if initiation is None else
              "run the available option with the largest `option_values` (initiation sets: "
              + initiation["push"]["text"] + "; " + initiation["grasp"]["text"] + ")")
    tests = "\n".join(f"- {o['name']} (cap {o['cap_steps']} actions): "
                      + "; ".join(c["text"] for c in o["termination"]["all"]) + "."
                      for o in (push, grasp))
    return f"""# VGPA policy: exported networks

From {src['method']} run `{src['run']}` (code {src['code_version']}). Three ONNX files
and `interface.json`, which says exactly what every input and output is; this page is the
control loop.

| file | inputs | outputs |
|---|---|---|
| `{net['high']['file']}` (π^H) | `observation` [N, {obs_dim}], `goal` [N, 2] | `option_values` [N, 2], `option` [N] (their argmax: 0 push, 1 grasp) |
| `{net['push']['file']}` (π_push) | `observation` [N, {obs_dim}], `desired_goal` [N, {goal_dim}] | `action` [N, 5] in [−1, 1] |
| `{net['grasp']['file']}` (π_grasp) | the same | the same |

Every input is float32 in **env units** (metres, radians, m/s, 0/1 flags): the fixed input
scales are inside the graphs. One observation vector feeds all three networks.

## The observation (`observation.slots` in interface.json)

| index | slot | unit | frame |
|---|---|---|---|
{slots}

{doc['frames']['world'][0].upper() + doc['frames']['world'][1:]}.
{doc['frames']['angles'][0].upper() + doc['frames']['angles'][1:]}.

## The control loop: {ctl['rate_hz']:g} Hz, one action every {ctl['period_s']:.6g} s

At the trial's start, keep the perceived target centre (`target_displacement` is measured
from it). Then at every control step:

1. Perceive the target's and the obstacles' centres; read the cup's pose and velocity;
   build the observation vector slot by slot.
2. If no option is running, or the running one has ended (its termination test below
   holds on this observation, or it has taken its cap of actions), call
   `{net['high']['file']}` with the observation and `goal` = {doc['high_level']['ask']}
   (harvest), and {choose}. A new push takes the perceived
   obstacle in the ROI nearest the target's axis as the one it handles
   (`perception.handled_obstacle`): rebuild the observation for the new option (its
   `handled_*` slots and the one-hot `option` slot).
3. Call the running option's network (`options[i].network`) with the observation and
   `desired_goal` = `options[i].desired_goal`.
4. Send the action, clipped to [−1, 1]: the commanded end-effector position moves by
   a·{act['per_step_translation_m'] * 1000:g} mm along each world axis, roll and pitch by
   a·{act['per_step_rotation_deg']:g}°; the commanded pose stays within `action.limits`.

Termination tests, on the observation, bounds inclusive (`options[i].termination.all`):

{tests}

```python
import json, numpy as np, onnxruntime as ort
spec = json.load(open("interface.json"))
high = ort.InferenceSession("{net['high']['file']}")
low = {{o["index"]: ort.InferenceSession(o["network"]) for o in spec["options"]}}
obs = np.zeros({obs_dim}, np.float32)          # your observation, env units, slot by slot
_, option = high.run(None, {{"observation": obs[None],
                             "goal": np.float32([spec["high_level"]["ask"]])}})
o = spec["options"][int(option[0])]
(action,) = low[o["index"]].run(None, {{"observation": obs[None],
                                       "desired_goal": np.float32([o["desired_goal"]])}})
```

## Checked

onnxruntime against the torch policy on {ver['inputs']} random inputs, every output within
|onnx − torch| ≤ atol + rtol·|torch| (atol {ver['atol']:.3g}, rtol {ver['rtol']:.3g}: float32
rounding over 256-unit layers): max |error| π^H {err['high']:.2g}, π_push {err['push']:.2g},
π_grasp {err['grasp']:.2g}, at most {max(used.values()):.0%} of that allowance; π^H's option
{'among the available options ' if ver['decision']['initiation_sets'] else ''}the same as
torch's on {ver['decision']['same_option']} of {ver['inputs']} inputs. In Python,
`vgpa_cli.policy.onnx_runtime.OnnxController` runs this loop on this folder.
"""


def _span(start: int, stop: int) -> str:
    return str(start) if stop - start == 1 else f"{start}–{stop - 1}"
