"""`interface.json`: everything a robot controller must know to call the exported networks.

Built from the code's own constants and the policy's world and config, never retyped:
the observation's slots from `OBS_LAYOUT` (with their fixed scales, though the graphs apply
them), the goal vector's fields from `envs.rewards`, the desired goal of each option from
`desired_goal`, the action's limits and the control rate from the `WorldConfig`, the option
caps from the run's config, and the option-termination tests from the `TaskConfig`'s
thresholds of Eqs. 8–10 and `stay_put`. What this module adds is words: the unit, frame and
meaning of each slot (`SLOT_DOCS`, checked to cover `OBS_LAYOUT` exactly).

The termination tests are stated on the observation vector itself, as conditions a
controller evaluates (`measure` over a `slot`, inclusive bounds): the perceived achieved goal
that `env.perceived_reached()` tests is made of the same perceived quantities, so a robot
needs nothing beyond the vector it feeds the networks (tested equal to the env's test along
whole trials). The document is validated against `vgpa_cli/data/interface.schema.json`.
"""

from __future__ import annotations

import json
import math
from importlib import resources
from typing import Any

import jsonschema

from vgpa_cli.policy.observation import GOAL_SCALE, HIGH_LEVEL_SLICES, OBS_SCALE
from vgpa_cli.methods.vgpa.pretrained import TrainedPolicy
from vgpa_cli.envs import rewards as R
from vgpa_cli.envs.harvest_env import HANDLED_TRACK
from vgpa_cli.policy.observation import MAX_OBSTACLES, OBS_DIM, OBS_LAYOUT
from vgpa_cli.export import networks as N
from vgpa_cli.perception.roi import way_radius

FORMAT, VERSION = "vgpa-policy-interface", 1
SCHEMA_FILE = "interface.schema.json"
WORLD_FRAME = ("world frame: x along the gutter, y across it (the camera looks along +y), "
               "z up; relative vectors are differences of world positions")
ANGLES = ("roll and pitch are PyBullet Euler angles of the cup (the orientation "
          "Rz(0)·Ry(pitch)·Rx(roll) about the world axes); its tilt from vertical is "
          "arccos(cos(roll)·cos(pitch))")

_XYZ = ("x", "y", "z")
SLOT_DOCS: dict[str, dict[str, Any]] = {
    "ee_minus_target": dict(
        unit="m", frame="world axes, relative to the perceived target centre",
        components=_XYZ,
        description="p_ee − p_target: the end-effector point (the centre of the cup's "
                    "cavity, {ee_below_rim} m below the rim) minus the perceived target "
                    "centre"),
    "roll_pitch": dict(
        unit="rad", frame="about the world x and y axes", components=("roll", "pitch"),
        description="the cup's measured roll and pitch (yaw is held at 0); see `angles`"),
    "ee_velocity": dict(
        unit="m/s", frame="world axes", components=_XYZ,
        description="the cup's linear velocity"),
    "target_below_gutter": dict(
        unit="m", frame="world z", components=("height",),
        description="the gutter's underside height ({gutter_z} m) minus the perceived "
                    "target centre's height"),
    "target_displacement": dict(
        unit="m", frame="world axes, relative to the target's first perceived place",
        components=_XYZ,
        description="the perceived target centre now minus where perception first saw it "
                    "in this trial"),
    "handled_minus_target": dict(
        unit="m", frame="world axes, relative to the perceived target centre",
        components=_XYZ,
        description="the obstacle being pushed, as perception tracks it (see `perception`), "
                    "minus the perceived target centre; zeros when none is handled (a grasp, "
                    "or a push with no obstacle in the ROI)"),
    "handled_present": dict(
        unit="1", frame="-", components=("present",),
        description="1 while a push handles an obstacle, else 0"),
    "obstacles_minus_target": dict(
        unit="m (x, y, z), 1 (present)",
        frame="world axes, relative to the perceived target centre",
        components=tuple(f"{k}.{c}" for k in range(MAX_OBSTACLES)
                         for c in (*_XYZ, "present")),
        description="the up-to-{max_obstacles} perceived obstacles nearest the target's "
                    "vertical axis (horizontal distance), nearest first: obstacle centre "
                    "minus the perceived target centre, then 1; zeros for an absent one"),
    "option": dict(
        unit="1", frame="-", components=R.OPTION_NAMES,
        description="one-hot of the option being run: (1, 0) push, (0, 1) grasp; set it "
                    "to the option whose network is called"),
}
"""Unit, frame and meaning of every observation slot (the words the code does not hold)."""

GOAL_FIELDS = (
    ("option", R.I_OPTION, "1", "one-hot of the option the goal belongs to (push, grasp)"),
    ("push_offset", slice(R.I_OFFSET, R.I_OFFSET + 1), "m",
     "push only: the handled obstacle's offset from the target that Eq. 8 measures "
     "(task.push_offset = '{push_offset}'); the desired value is the middle of Eq. 8's band"),
    ("ee_minus_target", R.I_DELTA, "m", "grasp only: p_ee − p_target (desired 0, Eq. 9)"),
    ("tilt", slice(R.I_TILT, R.I_TILT + 1), "rad", "the cup's tilt from vertical (desired 0)"),
    ("target_displacement", R.I_DISP, "m",
     "the target's displacement from where it hung (desired 0: it must stay put)"),
)
ACTION_COMPONENTS = ("dx", "dy", "dz", "droll", "dpitch")


def build_interface(policy: TrainedPolicy, check: N.Comparison,
                    versions: dict[str, str]) -> dict[str, Any]:
    """The interface document of `policy`'s export (`check`: onnxruntime against torch on
    the check inputs, `networks.compare`; `versions`: of the libraries used)."""
    world, task, cfg = policy.world, policy.world.task, policy.settings
    caps = {R.PUSH: cfg.low.push_cap, R.GRASP: cfg.low.grasp_cap}
    return {
        "format": FORMAT,
        "version": VERSION,
        "policy": {"method": policy.method, **policy.meta},
        "frames": {"world": WORLD_FRAME, "angles": ANGLES},
        "control": {
            "rate_hz": 1.0 / world.control_dt,
            "period_s": world.control_dt,
            "physics_time_step_s": world.physics.time_step,
            "substeps": world.physics.substeps,
            "max_steps_per_trial": task.max_steps,
            "text": f"one action per control step: {world.physics.substeps} physics steps of "
                    f"{world.physics.time_step:.6g} s ({1.0 / world.control_dt:g} Hz); a "
                    f"trial ends after {task.max_steps} steps",
        },
        "observation": _observation(policy),
        "goal": _goal(task),
        "action": _action(world),
        "networks": _networks(),
        "high_level": _high_level(task, cfg.high.initiation_sets, cfg.high.push_initiation),
        "options": [_option(o, task, caps[o]) for o in (R.PUSH, R.GRASP)],
        "perception": _perception(task),
        "verification": {**check.to_dict(), "versions": versions,
                         "text": "onnxruntime's outputs against the torch controller's on "
                                 "random inputs in env units: each output within |onnx − "
                                 "torch| ≤ atol + rtol·|torch| (numpy's allclose; float32 "
                                 "rounding), allowance_used the largest share of that bound "
                                 "taken; π^H's option (among the available options, with "
                                 "initiation sets) the same as torch's on decision."
                                 "same_option of the inputs"},
    }


def _observation(policy: TrainedPolicy) -> dict[str, Any]:
    if set(SLOT_DOCS) != set(OBS_LAYOUT):
        raise RuntimeError(f"SLOT_DOCS does not describe OBS_LAYOUT's slots exactly: "
                           f"{sorted(set(SLOT_DOCS) ^ set(OBS_LAYOUT))}")
    fill = {"ee_below_rim": policy.world.gripper.ee_below_rim,
            "gutter_z": policy.world.gutter.underside_z, "max_obstacles": MAX_OBSTACLES}
    slots = []
    for name, sl in sorted(OBS_LAYOUT.items(), key=lambda kv: kv[1].start):
        doc = SLOT_DOCS[name]
        if len(doc["components"]) != sl.stop - sl.start:
            raise RuntimeError(f"SLOT_DOCS['{name}'] names {len(doc['components'])} "
                               f"components for a slot of {sl.stop - sl.start}")
        slots.append({"name": name, "start": sl.start, "stop": sl.stop, "unit": doc["unit"],
                      "frame": doc["frame"], "components": list(doc["components"]),
                      "description": doc["description"].format(**fill),
                      "scale": [float(v) for v in OBS_SCALE[sl]]})
    return {"dim": OBS_DIM, "dtype": "float32", "slots": slots,
            "text": "unscaled, in env units (m, rad, m/s, flags); every position comes from "
                    "perception, plus the cup's own pose. The fixed `scale` of each component "
                    "is what the graphs multiply the input by: do not apply it yourself."}


def _goal(task) -> dict[str, Any]:
    fields = []
    for name, sl, unit, text in GOAL_FIELDS:
        fields.append({"name": name, "start": sl.start, "stop": sl.stop, "unit": unit,
                       "description": text.format(push_offset=task.push_offset),
                       "scale": [float(v) for v in GOAL_SCALE[sl]]})
    covered = sorted(i for f in fields for i in range(f["start"], f["stop"]))
    if covered != list(range(R.GOAL_DIM)):
        raise RuntimeError("GOAL_FIELDS does not cover the goal vector exactly")
    return {"dim": R.GOAL_DIM, "dtype": "float32", "fields": fields,
            "desired": {R.OPTION_NAMES[o]: [float(v) for v in R.desired_goal(o, task)]
                        for o in (R.PUSH, R.GRASP)},
            "text": "unscaled; feed `desired[option]` as desired_goal to that option's "
                    "network"}


def _action(world) -> dict[str, Any]:
    ac, g = world.action, world.gripper
    rot_rad = math.radians(ac.max_rotation_deg)
    comps = [{"name": n, "unit": "m", "per_step_at_1": ac.max_translation,
              "description": f"move the commanded end-effector position along world "
                             f"{axis} by a·{ac.max_translation * 1000:g} mm"}
             for n, axis in zip(ACTION_COMPONENTS[:3], _XYZ)]
    comps += [{"name": n, "unit": "rad", "per_step_at_1": rot_rad,
               "per_step_at_1_deg": ac.max_rotation_deg,
               "description": f"change the commanded {what} by a·{ac.max_rotation_deg:g}°"}
              for n, what in zip(ACTION_COMPONENTS[3:], ("roll", "pitch"))]
    if len(comps) != N.ACTION_DIM:
        raise RuntimeError("ACTION_COMPONENTS does not match the action's width")
    return {
        "dim": N.ACTION_DIM, "range": [-1.0, 1.0], "components": comps,
        "limits": {
            "per_step_translation_m": ac.max_translation,
            "per_step_rotation_deg": ac.max_rotation_deg,
            "workspace_xy_half_extent_m": ac.workspace_half_extent,
            "workspace_z_m": list(ac.workspace_z),
            "max_roll_pitch_deg": g.max_tilt_deg,
        },
        "text": f"each component is clipped to [−1, 1] (a non-finite one counts as 0) and "
                f"moves the cup's commanded pose, not its measured one: position by "
                f"a·{ac.max_translation * 1000:g} mm per axis, roll and pitch by "
                f"a·{ac.max_rotation_deg:g}°, interpolated linearly over the control step's "
                f"physics steps. The commanded position stays within "
                f"±{ac.workspace_half_extent:g} m of the target's rest position in x and y "
                f"and within z ∈ [{ac.workspace_z[0]:g}, {ac.workspace_z[1]:g}] m; roll and "
                f"pitch within ±{g.max_tilt_deg:g}°.",
    }


def _io(name: str, width: int | None, dtype: str, text: str) -> dict[str, Any]:
    return {"name": name, "shape": ["N"] if width is None else ["N", width], "dtype": dtype,
            "description": text}


def _networks() -> dict[str, Any]:
    obs = _io(N.OBSERVATION, OBS_DIM, "float32", "the observation vector (`observation`), "
              "unscaled")
    out = {N.HIGH: {
        "file": N.NETWORKS[N.HIGH],
        "inputs": [obs, _io(N.GOAL, N.HIGH_GOAL_DIM, "float32",
                            "g^H, the high-level goal: `high_level.goals`")],
        "outputs": [
            _io(N.OPTION_VALUES, N.HIGH_GOAL_DIM, "float32",
                "Q(s, g^H, o) for o = push, grasp: the mean of DIOL's two option-value nets"),
            _io(N.OPTION, None, "int64", "argmax of option_values (the first on a tie): the "
                "option to run, 0 push, 1 grasp")],
        "text": "π^H: which option to run. Reads only the slots in high_level.state_slots.",
    }}
    for o, name in enumerate(R.OPTION_NAMES):
        out[name] = {
            "file": N.NETWORKS[name],
            "inputs": [obs, _io(N.DESIRED_GOAL, R.GOAL_DIM, "float32",
                                f"the goal vector: goal.desired.{name}")],
            "outputs": [_io(N.ACTION, N.ACTION_DIM, "float32",
                            "the action in [−1, 1] (see `action`)")],
            "text": f"π_{name}: the low-level policy of option {o} ({name}), deterministic",
        }
    return out


def _high_level(task, initiation_sets: bool = False, push_open: str = "way") -> dict[str, Any]:
    state_index = set(N.HIGH_STATE_INDEX.tolist())
    used = [n for n, sl in OBS_LAYOUT.items() if set(range(sl.start, sl.stop)) <= state_index]
    ignored = [n for n in OBS_LAYOUT if n not in used]
    if sum(OBS_LAYOUT[n].stop - OBS_LAYOUT[n].start for n in used) != len(state_index):
        raise RuntimeError("HIGH_LEVEL_SLICES cut through an observation slot")
    doc = {
        "goals": {"separate": [1.0, 0.0], "harvest": [0.0, 1.0]},
        "ask": [0.0, 1.0],
        "state_slots": used, "ignored_slots": ignored,
        "state_slices": [[s.start, s.stop] for s in HIGH_LEVEL_SLICES],
        "text": "at a trial's first step, and whenever the running option has ended, call "
                "pi_high with the current observation and g^H = ask (harvest); run the "
                "option it returns (argmax of option_values). The slots in ignored_slots "
                "belong to the running option and are not read.",
    }
    if initiation_sets:
        doc["initiation"] = _initiation(task, push_open)
        doc["text"] = doc["text"].replace(
            "run the option it returns (argmax of option_values)",
            "run the available option (initiation) with the largest option_values")
    return doc


def _initiation(task, push_open: str = "way") -> dict[str, Any]:
    """The options' initiation sets (`high.initiation_sets`,
    `envs.harvest_env.available_options`) as a test on the observation: the push is open
    when a present obstacle slot lies in the grasp's way (`push_open = "way"`) or in the
    ROI (`"roi"`), the grasp always."""
    sl = OBS_LAYOUT["obstacles_minus_target"]
    radius = way_radius(task) if push_open == "way" else task.roi_radius
    where = "an obstacle in the grasp's way" if push_open == "way" else "an obstacle in the ROI"
    way = {"slot": "obstacles_minus_target", "stride": 4, "count": (sl.stop - sl.start) // 4,
           "present_component": 3, "horizontal_norm_max": radius,
           "dz_min": -task.roi_below, "dz_max": task.roi_above}
    return {
        R.OPTION_NAMES[R.PUSH]: {"any_obstacle": way, "text": (
            f"push is available when some obstacle k (components 4k..4k+3 of "
            f"obstacles_minus_target) is present (4k+3 = 1) with hypot(dx, dy) < "
            f"{radius * 1000:g} mm and {-task.roi_below * 1000:g} mm ≤ dz ≤ "
            f"{task.roi_above * 1000:g} mm: {where}; otherwise "
            "choose the grasp")},
        R.OPTION_NAMES[R.GRASP]: {"always": True, "text": "the grasp is always available"},
    }


def _option(option: int, task, cap: int) -> dict[str, Any]:
    tilt = {"measure": "tilt", "slot": "roll_pitch", "max": math.radians(task.capture_tilt_deg),
            "unit": "rad", "equation": "Eq. 10",
            "text": f"tilt = arccos(cos(roll)·cos(pitch)) ≤ {task.capture_tilt_deg:g}°"}
    put = {"measure": "norm", "slot": "target_displacement", "max": task.stay_put, "unit": "m",
           "equation": "stay put",
           "text": f"‖target_displacement‖ ≤ {task.stay_put * 1000:g} mm (task.stay_put): a "
                   f"sub-goal reached by knocking the target is a miss"}
    if option == R.PUSH and task.push_goal == "chain":
        return _option_doc(option, task, cap, _chain_conditions(task) + [put, tilt])
    if option == R.PUSH:
        lo, hi = task.push_band
        lateral = task.push_offset == "lateral"
        measure = "horizontal_norm" if lateral else "abs_x"
        what = "hypot(dx, dy)" if lateral else "|dx|"
        first = {"measure": measure, "slot": "handled_minus_target", "min": lo, "max": hi,
                 "unit": "m", "requires": "handled_present", "equation": "Eq. 8",
                 "text": f"{lo * 1000:g} mm ≤ {what} of handled_minus_target ≤ {hi * 1000:g} "
                         f"mm (task.push_offset = '{task.push_offset}'), with "
                         f"handled_present = 1: a push with nothing to push never ends on "
                         f"this test"}
    else:
        first = {"measure": "norm", "slot": "ee_minus_target", "max": task.capture_distance,
                 "unit": "m", "equation": "Eq. 9",
                 "text": f"‖ee_minus_target‖ ≤ {task.capture_distance * 1000:g} mm"}
    return _option_doc(option, task, cap, [first, put, tilt])


def _chain_conditions(task) -> list[dict[str, Any]]:
    """`task.push_goal = "chain"`: the fitted box of `envs.chaining` as conditions on the
    observation: the handled obstacle's horizontal distance from the target's axis, and the
    cup's offset along and across the direction to it."""
    lo, hi = task.chain_offset
    a_lo, a_hi = task.chain_along
    req = {"unit": "m", "requires": "handled_present", "equation": "chain"}
    return [
        {"measure": "horizontal_norm", "slot": "handled_minus_target", "min": lo, "max": hi,
         **req, "text": f"{lo * 1000:g} mm ≤ hypot(dx, dy) of handled_minus_target ≤ "
                        f"{hi * 1000:g} mm (the grasp's initiation set, fitted: "
                        f"task.chain_offset), with handled_present = 1"},
        {"measure": "along", "slot": "ee_minus_target", "toward": "handled_minus_target",
         "min": a_lo, "max": a_hi, **req,
         "text": f"{a_lo * 1000:g} mm ≤ the cup's horizontal offset from the target's axis "
                 f"along the direction to the handled obstacle ≤ {a_hi * 1000:g} mm "
                 f"(task.chain_along)"},
        {"measure": "across_abs", "slot": "ee_minus_target", "toward": "handled_minus_target",
         "max": task.chain_across, **req,
         "text": f"|the cup's horizontal offset across that direction| ≤ "
                 f"{task.chain_across * 1000:g} mm (task.chain_across)"},
    ]


def _option_doc(option: int, task, cap: int, conditions: list[dict[str, Any]]
                ) -> dict[str, Any]:
    name = R.OPTION_NAMES[option]
    return {
        "index": option, "name": name, "network": N.NETWORKS[name],
        "desired_goal": [float(v) for v in R.desired_goal(option, task)],
        "cap_steps": cap,
        "termination": {"all": conditions,
                        "text": f"before each action, the running {name} has ended if "
                                f"every condition holds on the current observation (bounds "
                                f"inclusive) or it has already taken {cap} actions "
                                f"(cap_steps); then pi_high chooses again"},
    }


def _perception(task) -> dict[str, Any]:
    return {
        "roi": {"radius_m": task.roi_radius, "above_m": task.roi_above,
                "below_m": task.roi_below,
                "text": f"a vertical cylinder about the perceived target's axis, radius "
                        f"{task.roi_radius * 1000:g} mm, from {task.roi_above * 1000:g} mm "
                        f"above its centre to {task.roi_below * 1000:g} mm below (strict "
                        f"inside laterally, inclusive in height)"},
        "handled_obstacle": (
            "when a push begins, the perceived obstacle inside the ROI nearest the target's "
            "axis; afterwards, each frame, the detection nearest its last place if within "
            f"{HANDLED_TRACK * 1000:g} mm (else its last place is kept: the cup hides it)"),
        "handled_track_m": HANDLED_TRACK,
        "target_first_seen": "target_displacement is measured from the perceived target "
                             "centre of the trial's first frame",
        "vision_guided_option": (
            "push if any perceived obstacle is inside the ROI, else grasp (Sec. III-B; for "
            "reference: pi_high decides here)" if task.push_goal != "chain" else
            f"push if a perceived obstacle inside the ROI hangs nearer the target's axis "
            f"than {task.chain_clear * 1000:g} mm (task.chain_clear: the rising wall deflects "
            f"the others), else grasp (for reference: pi_high decides here)"),
    }


def schema() -> dict[str, Any]:
    """The JSON Schema of `interface.json` (shipped as package data)."""
    text = resources.files("vgpa_cli").joinpath("data", SCHEMA_FILE).read_text()
    return json.loads(text)


def validate_interface(doc: dict[str, Any]) -> None:
    """Raise `jsonschema.ValidationError` if `doc` breaks the schema."""
    jsonschema.validate(doc, schema(), cls=jsonschema.Draft202012Validator)
