"""Perception accuracy and speed over both scenario suites, at rest and after random pushes.

For every scenario of DIR/train and DIR/test (as `vgpa scenarios gen --out DIR` writes them)
the camera observer perceives the scene at rest, then after each of `--pushes` random gripper
pushes (the cup driven up into the cluster at a random offset and swept sideways: the cup in
view, fruit displaced) and again after the cup drew back (fruit swinging). The observer
perceives every control step in between, as it does in the harvest env (its memory of what
the cup hides is only as good as its last look); those frames are not scored. Each scored
frame is scored against the simulator:

- recall: detected fruit / fruit with ≥ 20 % of their silhouette visible (segmentation mask);
- precision: detections matching a true fruit of their class (within 20 mm) / detections;
- mean / p95 3-D error of matched detections (mm);
- target_found: frames in which the target the observer hands the policy — detected in the
  frame, or remembered, or carried by the cup that swallowed it — lies within the 20 mm gate
  recall uses of the true target (by level in `target_found_by_level`);
- target_detected: frames in which this frame's detections hold the target (issue 15 called
  this target_found), also among frames where it is ≥ 20 % visible
  (`target_detected_visible`) and by level among those (`target_recall_by_level`): a target
  inside the cup or behind its wall is in no image, and no detector finds it;
- target_error_mm: the detected target's mean distance from the true target with no match
  gate (a knocked camera moves every estimate by about the knock, past the 20 mm gate);
- vg_accuracy: frames where the observer's vision-guided option (push iff an obstacle centre
  is in the ROI) equals the one from ground truth;
- ms_per_frame: detection + localisation (+ ROI) per frame; rendering is timed apart.

It also fits the noise model of perceived positions from the measurements of the *training*
split only (`--noise-split train`, the default) and writes it (`--noise-out`; the shipped one
is `vgpa_cli/data/noise_model.json`): the noisy observer that training uses must not carry
anything measured on the held-out test scenes. `--split` chooses what the accuracy figures
measure; the noise model is fitted on the part of it that `--noise-split` names (unshifted
frames only).

With `--shift` (issue 15) the same frames are measured again under each named domain shift
(`camera-pose`, `depth-noise`, `lighting`, … or a TOML file; repeat the option or give a comma
list): scene s draws the sample of its trial 0, `trial_seed(s, 0)`, as `vgpa eval` would, and
the random pushes are the same as unshifted (a sensor shift leaves the physics alone). The
unshifted pass always runs first: the targets, the noise model and the top-level numbers are
its own; `by_shift` holds each pass's recall, precision, 3-D error and VG accuracy and the
markdown table beside `--out` (same name, `.md`) sets them side by side.

With `--calibrate cup` the camera calibrates itself from the cup at each scene's first frame
(`perception.calibrate`, issue 27), as `vgpa eval --calibrate cup` does: under
`--shift camera-pose` that is what puts the knocked camera's fruit back where they are.

    python benchmarks/perception.py --suite scenarios [--detector color|mask|yolo]
        [--weights FILE] [--out reports/perception.json] [--pushes 2] [--split both|train|test]
        [--shift camera-pose,depth-noise,lighting] [--calibrate none|cup]
        [--noise-out FILE] [--noise-split train|test|both]
"""

from __future__ import annotations

import argparse
import json
import platform
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
from rich.progress import track as progress

import vgpa_cli  # noqa: F401
from vgpa_cli.config import CALIBRATIONS, WorldConfig
from vgpa_cli.envs.observers import CameraObserver
from vgpa_cli.errors import VgpaError
from vgpa_cli.evaluation.protocol import trial_seed
from vgpa_cli.perception.detectors import make_detector
from vgpa_cli.perception.noise import NoiseModel
from vgpa_cli.perception.roi import vision_guided_option
from vgpa_cli.perception.visibility import mask_visibility, ray_visibility
from vgpa_cli.scenarios.io import load_suite
from vgpa_cli.sim.shift import NO_SHIFT, Shift, load_shift, shifted_trial
from vgpa_cli.sim.world import World

MIN_VISIBLE = 0.2
MATCH_GATE = 0.020
TARGETS = {"recall": (">=", 0.98), "mean_error_mm": ("<=", 5.0), "p95_error_mm": ("<=", 10.0),
           "vg_accuracy": (">=", 0.98), "vg_accuracy_pushed": (">=", 0.97),
           "target_found": (">=", 0.98), "ms_per_frame": ("<=", 10.0)}


def match(truth: list[tuple[np.ndarray, str]], ests: list[tuple[np.ndarray, str]]
          ) -> dict[int, int]:
    """Greedy nearest matching of estimates to true fruit of the same class within the gate:
    true index → estimate index."""
    pairs = sorted((float(np.linalg.norm(e - t)), i, j)
                   for i, (t, tl) in enumerate(truth) for j, (e, el) in enumerate(ests)
                   if tl == el)
    out: dict[int, int] = {}
    used: set[int] = set()
    for d, i, j in pairs:
        if d > MATCH_GATE:
            break
        if i not in out and j not in used:
            out[i] = j
            used.add(j)
    return out


def push_moves(world: World, rng: np.random.Generator) -> list[np.ndarray]:
    """A random push: to a random point under and around the target, then a sideways sweep."""
    assert world.scenario is not None
    t = np.asarray(world.scenario.target.rest_position)
    goal = t + np.array([rng.uniform(-0.025, 0.025), rng.uniform(-0.015, 0.015),
                         rng.uniform(-0.045, -0.005)])
    ee = world.state().ee
    moves = []
    for _ in range(14):
        step = np.clip((goal - ee) / world.cfg.action.max_translation, -1, 1)
        moves.append(step)
        ee = ee + step * world.cfg.action.max_translation
    sweep = rng.normal(size=2)
    sweep = sweep / np.linalg.norm(sweep)
    moves += [np.array([sweep[0], sweep[1], 0.0])] * int(rng.integers(2, 5))
    return [np.r_[m, 0.0, 0.0] for m in moves]


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawTextHelpFormatter)
    ap.add_argument("--suite", required=True, help="folder holding train/ and test/")
    ap.add_argument("--detector", default="color", choices=["color", "mask", "yolo"])
    ap.add_argument("--weights", default=None, help="detector weights (yolo)")
    ap.add_argument("--out", default="reports/perception.json")
    ap.add_argument("--noise-out", default="reports/noise_model.json",
                    help="where to write the fitted noise model")
    ap.add_argument("--pushes", type=int, default=2, help="random pushes per scenario")
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--limit", type=int, default=0, help="use only the first N scenarios")
    ap.add_argument("--split", default="both", choices=["both", "train", "test"],
                    help="which suites under --suite to measure (test: the held-out one only, "
                         "e.g. for a detector trained on scenes of the training suite)")
    ap.add_argument("--noise-split", default="train", choices=["train", "test", "both"],
                    help="which measured split the noise model is fitted on (default train: "
                         "training never sees the test suite; a model fitted on test scenes "
                         "is for comparing detectors, never for training)")
    ap.add_argument("--calibrate", default="none", choices=list(CALIBRATIONS),
                    help="the camera's self-calibration (perception.calibrate): none, or cup "
                         "(from the cup and the gutter at each scene's first frame)")
    ap.add_argument("--shift", action="append", default=[],
                    help="also measure under this domain shift (a name or a TOML file; "
                         "repeat, or a comma list), e.g. camera-pose,depth-noise,lighting")
    args = ap.parse_args()
    try:
        run(args)
    except VgpaError as e:
        print(f"error: {e}", file=sys.stderr)
        raise SystemExit(2) from None


def run(args: argparse.Namespace) -> None:
    root = Path(args.suite)
    folders = [root / "train", root / "test"]
    if not all(f.is_dir() for f in folders):
        raise VgpaError(f"{root}: expected train/ and test/ inside (vgpa scenarios gen --out DIR)")
    if getattr(args, "split", "both") != "both":
        folders = [root / args.split]
    noise_split = getattr(args, "noise_split", "train")
    fit_on = [f.name for f in folders if noise_split in ("both", f.name)]
    if not fit_on:
        raise VgpaError(f"--noise-split {noise_split}: that split is not measured "
                        f"(--split {args.split}); measure it, or name the split measured")
    loaded = {f.name: load_suite(f) for f in folders}
    split_of = {s.id: name for name, suite in loaded.items() for s in suite}
    scenarios = [s for suite in loaded.values() for s in suite]
    if args.limit:
        scenarios = scenarios[: args.limit]
    shifts = [load_shift(name) for spec in getattr(args, "shift", []) for name in
              str(spec).split(",") if name.strip() and name.strip() != NO_SHIFT]
    cfg = WorldConfig().with_calibration(getattr(args, "calibrate", "none"))
    world = World(cfg)
    detector = make_detector(args.detector, world=world, weights=args.weights)
    result, records = measure(world, detector, scenarios, args, None, split_of)
    by_shift = {NO_SHIFT: _summary(result)}
    for shift in shifts:
        assert shift is not None
        by_shift[shift.name] = _summary(
            measure(world, detector, scenarios, args, shift, split_of)[0])
        by_shift[shift.name]["varies"] = shift.summary()
    world.close()
    if shifts:
        result["by_shift"] = by_shift
    Path(args.out).parent.mkdir(parents=True, exist_ok=True)
    Path(args.out).write_text(json.dumps(result, indent=2) + "\n")
    table = shift_table(by_shift, args.detector, len(scenarios))
    Path(args.out).with_suffix(".md").write_text(table)
    fitted = [r for r in records if r["split"] in fit_on]
    model = NoiseModel.fit(fitted, detector=args.detector, source={
        "suites": [str(root / name) for name in fit_on], "split": "+".join(fit_on),
        "note": ("fitted on the training split only: no held-out test scene went into it"
                 if fit_on == ["train"] else
                 "fitted on held-out test scenes: for comparing detectors, never for training"),
        "frames": sum(result["frames_by_split"].get(name, 0) for name in fit_on),
        "fruit_measured": len(fitted), "pushes": args.pushes, "seed": args.seed,
        "code": _git_version(), "date": time.strftime("%Y-%m-%d")})
    model.save(args.noise_out)
    for k in ("recall", "precision", "mean_error_mm", "p95_error_mm", "vg_accuracy",
              "vg_accuracy_pushed", "target_found", "target_detected", "ms_per_frame"):
        flag = "" if k not in TARGETS else ("  ok" if result["targets_met"][k] else "  MISSED")
        print(f"{k:>16}: {result[k]}{flag}")
    print(f"{'render ms':>16}: {result['render_ms_per_frame']} (excluded)  "
          f"frames: {result['frames']}")
    if shifts:
        print(table, end="")
    print(f"wrote {args.out}, {Path(args.out).with_suffix('.md')} and {args.noise_out}")


SUMMARY = ("frames", "recall", "precision", "mean_error_mm", "p95_error_mm", "target_found",
           "target_detected", "target_error_mm", "vg_accuracy", "vg_accuracy_pushed",
           "ms_per_frame")


def _summary(result: dict) -> dict:
    return {k: result[k] for k in SUMMARY}


def shift_table(by_shift: dict[str, dict], detector: str, scenes: int) -> str:
    """The per-shift numbers as a markdown table."""
    lines = [f"Perception under domain shift ({detector} detector, {scenes} scenes; "
             "ms on a shared 2-core machine: noisy)", "",
             "| shift | frames | recall | precision | mean 3-D error (mm) | p95 (mm) | "
             "target found | target detected | target error (mm) | VG accuracy | "
             "VG accuracy (pushed) | ms/frame |",
             "|---|---|---|---|---|---|---|---|---|---|---|---|"]
    for name, r in by_shift.items():
        lines.append(f"| {name} | {r['frames']} | {r['recall']:.3f} | {r['precision']:.3f} | "
                     f"{r['mean_error_mm']:.2f} | {r['p95_error_mm']:.2f} | "
                     f"{r['target_found']:.3f} | {r['target_detected']:.3f} | "
                     f"{r['target_error_mm']:.2f} | {r['vg_accuracy']:.3f} | "
                     f"{r['vg_accuracy_pushed']:.3f} | {r['ms_per_frame']:.1f} |")
    lines += ["", "recall and the 3-D errors count a detection within 20 mm of a fruit of its "
              "class; target found: the target handed to the policy (detected, remembered or "
              "carried by the cup) within 20 mm of the true one; target detected: in the "
              "frame's own detections; target error: the detected target's distance from the "
              "true one, ungated."]
    return "\n".join(lines) + "\n"


def measure(world: World, detector, scenarios, args: argparse.Namespace, shift: Shift | None,
            split_of: dict[str, str]) -> tuple[dict, list[dict]]:
    """One pass over the scenes (under `shift`, if any): the metrics and the noise records."""
    cfg = world.cfg
    g = cfg.gripper
    visible = detected = n_est = n_correct = 0
    errors: list[float] = []
    target_err: list[float] = []
    vg_ok = vg_raw_ok = frames = 0
    level_ok = 0
    det_ms: list[float] = []
    render_ms: list[float] = []
    records: list[dict] = []
    split_frames: dict[str, int] = {}
    by_kind = {"rest": [0, 0], "pushed": [0, 0], "withdrawn": [0, 0]}  # recall per frame kind
    vg_kind = {"rest": [0, 0], "pushed": [0, 0], "withdrawn": [0, 0]}
    rng = np.random.default_rng(args.seed)
    label = args.detector if shift is None else f"{args.detector}, {shift.name}"
    target_handed = 0
    level_counts: dict[str, list[int]] = {}  # level → [frames, found, visible, detected]
    for s in progress(scenarios, description=f"perception ({label})"):
        if shift is None:
            world.load(s)
        else:
            trial = shifted_trial(shift.sample(trial_seed(s, 0), cfg.camera), s, cfg)
            world.load(trial.scenario, fruit=trial.fruit, camera=trial.camera)
        obs = CameraObserver(detector)
        obs.reset(world, rng)
        sequence = [("rest", [])]
        for _ in range(args.pushes):
            moves = push_moves(world, rng)
            sequence += [("pushed", moves), ("withdrawn", [np.array([0, 0, -1.0, 0, 0])] * 6)]
        for kind, moves in sequence:
            for a in moves:
                world.step(a)
                obs.perceive(world, world.state())  # as the env does: every control step
            if kind == "withdrawn":
                world.settle(0.3)
            state = world.state()
            if world.outcome(state).reason in ("dropped_target", "unstable"):
                break  # the scene is gone; frames of a fallen fruit measure nothing
            r0 = obs.render_time
            perceived = obs.perceive(world, state)
            render_ms.append((obs.render_time - r0) * 1e3)
            fp = obs.last_frame
            assert fp is not None
            det_ms.append(fp.timings["total_s"] * 1e3)
            frames += 1
            split_frames[split_of[s.id]] = split_frames.get(split_of[s.id], 0) + 1
            truth = [(f.position, "ripe" if f.is_target else "unripe") for f in state.fruits]
            ests = ([(fp.target.position, "ripe")] if fp.target is not None else [])
            ests += [(o.position, "unripe") for o in fp.obstacles]
            m = match(truth, ests)
            vis_mask = [mask_visibility(obs.frame, fr.uid, st.position, st.radius)
                        for fr, st in zip(world.fruits, state.fruits)]
            vis_ray = ray_visibility(world.camera_pose().eye, [f.position for f in state.fruits],
                                     [f.radius for f in state.fruits],
                                     (state.ee, state.axis, g.outer_radius,
                                      g.height - g.ee_below_rim, g.ee_below_rim))
            for i, st in enumerate(state.fruits):
                hit = i in m
                if vis_mask[i] >= MIN_VISIBLE:
                    visible += 1
                    detected += hit
                    by_kind[kind][0] += 1
                    by_kind[kind][1] += hit
                err = (ests[m[i]][0] - st.position) if hit else None
                if hit:
                    errors.append(float(np.linalg.norm(err)) * 1e3)
                records.append({"split": split_of[s.id], "level": s.level,
                                "visibility": float(vis_ray[i]),
                                "detected": hit,
                                "error": None if err is None else [float(v) for v in err]})
            n_est += len(ests)
            n_correct += len(m)
            if fp.target is not None:  # this frame's detection, with no match gate
                target_err.append(float(np.linalg.norm(fp.target.position
                                                       - state.target.position)) * 1e3)
            handed = float(np.linalg.norm(perceived.target - state.target.position)) < MATCH_GATE
            target_handed += handed
            lv = level_counts.setdefault(s.level, [0, 0, 0, 0])
            lv[0] += 1
            lv[1] += handed
            if vis_mask[0] >= MIN_VISIBLE:
                lv[2] += 1
                lv[3] += fp.target is not None
            true_vg = vision_guided_option(state.target.position,
                                           [o.position for o in state.obstacles], cfg.task)
            agree = vision_guided_option(perceived.target, perceived.obstacles, cfg.task) == true_vg
            vg_ok += agree
            vg_kind[kind][0] += 1
            vg_kind[kind][1] += agree
            vg_raw_ok += fp.option == true_vg
            if kind == "rest":
                level_ok += fp.occlusion_level == s.level
    err = np.asarray(errors) if errors else np.array([np.nan])
    result = {
        "recall": round(detected / max(visible, 1), 4),
        "precision": round(n_correct / max(n_est, 1), 4),
        "mean_error_mm": round(float(err.mean()), 3),
        "p95_error_mm": round(float(np.percentile(err, 95)), 3),
        "vg_accuracy": round(vg_ok / max(frames, 1), 4),
        "ms_per_frame": round(float(np.mean(det_ms)), 3),
        "detector": args.detector,
        "frames": frames,
        "frames_by_split": split_frames,
        "scenarios": len(scenarios),
        "fruit_visible_20pct": visible,
        "max_error_mm": round(float(err.max()), 3),
        "target_found": round(target_handed / max(frames, 1), 4),
        "target_detected": round(len(target_err) / max(frames, 1), 4),
        "target_detected_visible": round(sum(v[3] for v in level_counts.values())
                                         / max(sum(v[2] for v in level_counts.values()), 1), 4),
        "target_found_by_level": {k: round(v[1] / max(v[0], 1), 4)
                                  for k, v in level_counts.items()},
        "target_recall_by_level": {k: round(v[3] / max(v[2], 1), 4)
                                   for k, v in level_counts.items()},
        "target_error_mm": round(float(np.mean(target_err)) if target_err else float("nan"), 3),
        "p95_ms_per_frame": round(float(np.percentile(det_ms, 95)), 3),
        "render_ms_per_frame": round(float(np.mean(render_ms)), 3),
        "vg_accuracy_single_frame": round(vg_raw_ok / max(frames, 1), 4),
        "level_accuracy_at_rest": round(level_ok / max(len(scenarios), 1), 4),
        "recall_by_frame": {k: round(v[1] / max(v[0], 1), 4) for k, v in by_kind.items()},
        "vg_accuracy_by_frame": {k: round(v[1] / max(v[0], 1), 4) for k, v in vg_kind.items()},
        "vg_accuracy_pushed": round(vg_kind["pushed"][1] / max(vg_kind["pushed"][0], 1), 4),
        "calibrate": cfg.perception.label(),
        "machine": f"{platform.machine()} {platform.processor() or ''}".strip(),
        "note": "ms on a shared 2-core machine: noisy; rendering excluded from ms_per_frame",
    }
    result["targets_met"] = {k: (result[k] >= v if op == ">=" else result[k] <= v)
                             for k, (op, v) in TARGETS.items()}
    return result, records


def _git_version() -> str:
    try:
        return subprocess.run(["git", "rev-parse", "--short", "HEAD"], capture_output=True,
                              text=True, check=True).stdout.strip()
    except (OSError, subprocess.CalledProcessError):
        return "unknown"


if __name__ == "__main__":
    main()
