"""How well the camera calibrates itself from the cup: the estimate's error against the true
camera pose under `camera-pose` draws (issue 27).

For every scene of the suite × `--trials` trials, trial k of scene s draws the camera-pose
shift's sample of `trial_seed(s, k)` (exactly the knock `vgpa eval --shift camera-pose` gives
that trial), the world is loaded as the trial starts (the cup at its start pose, with the
trial's start jitter), the knocked camera renders its first frame and
`perception.extrinsics.calibrate` estimates the correction from it. The error is the
distance between the corrected and the true camera eye (mm) and the angle between their
orientations (degrees); the nominal pose's own error (what perception had without the
calibration) is reported beside it. A calibration that keeps the nominal pose is counted
with that pose's error and listed by reason.

    python benchmarks/camera_calibration.py --suite scenarios/test
        [--trials 3] [--shift camera-pose|all|FILE] [--out reports/camera_calibration.json]
        [--cost 20]

`--cost N` also measures what the calibration costs a robot per control step: trial 0 of
the first N scenes, unshifted, camera perception, the tuned `scripted-push`, run once with
`calibrate = "none"` and once with `"cup"`, interleaved scene by scene in this one process
so that the shared machine's load falls on both alike; compute time (perception +
decision) per step of each, their difference and ratio, and the successes of each
(`cost` in the output).

Writes `median_mm`, `p95_mm`, `median_deg`, `p95_deg`, `frames` (and the nominal pose's,
the fallbacks by reason, ms per calibration) to `--out`. Must hold on the test suite under
camera-pose: median ≤ 2 mm and ≤ 0.3°, 95th percentile ≤ 5 mm and ≤ 0.8°. Times are on a
shared 2-core machine: noisy.
"""

from __future__ import annotations

import argparse
import json
import platform
import sys
import time
from pathlib import Path

import numpy as np

import vgpa_cli  # noqa: F401
from vgpa_cli.config import WorldConfig
from vgpa_cli.envs.harvest_env import StrawberryHarvestEnv
from vgpa_cli.errors import VgpaError
from vgpa_cli.evaluation.protocol import trial_seed
from vgpa_cli.perception.extrinsics import calibrate, pose_error
from vgpa_cli.scenarios.io import load_suite
from vgpa_cli.sim.shift import load_shift

TARGETS = {"median_mm": 2.0, "p95_mm": 5.0, "median_deg": 0.3, "p95_deg": 0.8}


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__,
                                 formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--suite", required=True, help="a folder of scenario .json files")
    ap.add_argument("--trials", type=int, default=3, help="trials (shift draws) per scene")
    ap.add_argument("--shift", default="camera-pose",
                    help="the shift drawn (a name or TOML file; it must knock the camera)")
    ap.add_argument("--limit", type=int, default=0, help="use only the first N scenes")
    ap.add_argument("--cost", type=int, default=0, metavar="N",
                    help="also time none against cup on trial 0 of the first N scenes")
    ap.add_argument("--out", default="reports/camera_calibration.json")
    args = ap.parse_args(argv)
    try:
        return run(args)
    except VgpaError as e:
        print(f"error: {e}", file=sys.stderr)
        return 2


def run(args) -> int:
    if args.trials < 1:
        raise VgpaError("--trials must be ≥ 1")
    shift = load_shift(args.shift)
    if shift is None:
        raise VgpaError("--shift: give a shift that knocks the camera (camera-pose, all, …)")
    scenarios = load_suite(args.suite)
    if args.limit:
        scenarios = scenarios[: args.limit]
    # the harvest env builds each trial's world exactly as an evaluation does
    env = StrawberryHarvestEnv(scenarios=scenarios, world_config=WorldConfig(), shift=shift)
    rows = []
    t0 = time.perf_counter()
    try:
        for s in scenarios:
            for k in range(args.trials):
                env.reset(seed=trial_seed(s, k), options={"scenario": s})
                world = env.world
                frame = world.render_camera()
                cal = calibrate(frame, world.known_boxes())
                truth = frame.true_view or frame.view
                mm, deg = pose_error(cal.view, truth)
                mm0, deg0 = pose_error(frame.view, truth)
                rows.append({"scene": s.id, "level": s.level, "trial": k, "ok": cal.ok,
                             "reason": cal.reason, "mm": mm, "deg": deg, "nominal_mm": mm0,
                             "nominal_deg": deg0, "rms_mm": cal.rms_mm,
                             "cup_points": cal.cup_points, "ms": 1e3 * cal.seconds})
    finally:
        env.close()
    result = summarise(rows, args, time.perf_counter() - t0)
    if args.cost:
        result["cost"] = cost(scenarios[: args.cost])
        c = result["cost"]
        print(f"{'cost':>12}: {c['cup_ms_per_step']:.2f} ms per step with cup, "
              f"{c['none_ms_per_step']:.2f} without: +{c['extra_ms_per_step']:.2f} ms "
              f"(× {c['ratio']:.2f}); successes {c['cup_successes']} vs {c['none_successes']} "
              f"of {c['trials']}")
    Path(args.out).parent.mkdir(parents=True, exist_ok=True)
    Path(args.out).write_text(json.dumps(result, indent=2) + "\n")
    for k in ("median_mm", "p95_mm", "median_deg", "p95_deg"):
        flag = "ok" if result["targets_met"][k] else "MISSED"
        print(f"{k:>12}: {result[k]:.4f} (nominal {result['nominal'][k]:.2f})  {flag}")
    print(f"{'frames':>12}: {result['frames']}, fitted {result['fitted']}, kept nominal "
          f"{result['fallbacks'] or 0}; {result['ms_per_calibration']:.1f} ms per calibration")
    print(f"wrote {args.out}")
    return 0


def cost(scenarios) -> dict:
    """Compute ms per control step of the scripted push with and without the cup
    calibration, trial by trial interleaved (see the module docstring)."""
    from vgpa_cli.envs.observers import CameraObserver
    from vgpa_cli.evaluation.protocol import run_trial
    from vgpa_cli.training.methods import method

    envs = {c: StrawberryHarvestEnv(scenarios=scenarios,
                                    world_config=WorldConfig().with_calibration(c),
                                    observer=CameraObserver("color")) for c in ("none", "cup")}
    total = {c: [0.0, 0, 0] for c in envs}  # compute s, steps, successes
    try:
        for s in scenarios:
            for c, env in envs.items():
                r = run_trial(env, method("scripted-push").controller(None), s, 0)
                total[c][0] += r.compute_time_s
                total[c][1] += r.steps
                total[c][2] += r.success
    finally:
        for env in envs.values():
            env.close()
    ms = {c: 1e3 * v[0] / max(v[1], 1) for c, v in total.items()}
    return {"trials": len(scenarios), "method": "scripted-push",
            "none_ms_per_step": round(ms["none"], 3), "cup_ms_per_step": round(ms["cup"], 3),
            "extra_ms_per_step": round(ms["cup"] - ms["none"], 3),
            "ratio": round(ms["cup"] / max(ms["none"], 1e-9), 3),
            "none_successes": total["none"][2], "cup_successes": total["cup"][2],
            "steps": {c: v[1] for c, v in total.items()}}


def summarise(rows: list[dict], args, wall: float) -> dict:
    mm = np.array([r["mm"] for r in rows])
    deg = np.array([r["deg"] for r in rows])
    mm0 = np.array([r["nominal_mm"] for r in rows])
    deg0 = np.array([r["nominal_deg"] for r in rows])
    fallbacks: dict[str, int] = {}
    for r in rows:
        if not r["ok"]:
            fallbacks[r["reason"]] = fallbacks.get(r["reason"], 0) + 1

    def stats(a: np.ndarray, b: np.ndarray) -> dict:
        return {"median_mm": round(float(np.median(a)), 4),
                "p95_mm": round(float(np.percentile(a, 95)), 4),
                "max_mm": round(float(a.max()), 4),
                "median_deg": round(float(np.median(b)), 4),
                "p95_deg": round(float(np.percentile(b, 95)), 4),
                "max_deg": round(float(b.max()), 4)}

    out = {**stats(mm, deg), "frames": len(rows), "fitted": sum(r["ok"] for r in rows),
           "fallbacks": fallbacks, "nominal": stats(mm0, deg0),
           "ms_per_calibration": round(float(np.mean([r["ms"] for r in rows])), 2),
           "p95_ms_per_calibration": round(float(np.percentile([r["ms"] for r in rows], 95)), 2),
           "median_rms_mm": round(float(np.nanmedian([r["rms_mm"] for r in rows])), 4),
           "suite": str(args.suite), "shift": args.shift, "trials_per_scene": args.trials,
           "wall_s": round(wall, 1),
           "machine": f"{platform.machine()} {platform.processor() or ''}".strip(),
           "note": "error = corrected vs true camera: eye distance (mm), rotation angle "
                   "(deg); a fallback counts with the nominal pose's error; ms on a shared "
                   "2-core machine: noisy",
           "by_level": {lvl: stats(mm[[r["level"] == lvl for r in rows]],
                                   deg[[r["level"] == lvl for r in rows]])
                        for lvl in dict.fromkeys(r["level"] for r in rows)},
           "worst": sorted(({k: r[k] for k in ("scene", "trial", "ok", "reason", "mm", "deg")}
                            for r in rows), key=lambda r: -r["mm"])[:5]}
    out["targets_met"] = {k: out[k] <= v for k, v in TARGETS.items()}
    return out


if __name__ == "__main__":
    raise SystemExit(main())
