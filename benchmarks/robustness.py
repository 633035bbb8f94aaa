"""The issue-15 benchmark: every method under every named domain shift, then the robustness table.

    python benchmarks/robustness.py                                       # everything in the DB
    python benchmarks/robustness.py --db sqlite:///runs/robustness.db --methods direct,oracle
    python benchmarks/robustness.py --shifts camera-pose,lighting --trials 1
    python benchmarks/robustness.py --db sqlite:///runs/sweep.db --seeds 0   # seed-0 runs only
    python benchmarks/robustness.py --db sqlite:///runs/robustness27.db --pretrained \
        --methods scripted-push --calibrate none,cup            # issue 27's table

What it evaluates: every baseline (`direct`, `scripted-push`, the privileged `oracle`) and
every FINISHED trained run in the database (`--methods` keeps some: a baseline's name, or a
trained method's name for all its finished runs), on the held-out suite (60 scenes) ×
`--trials` trials, unshifted and under each shift of `--shifts` (default: every named one),
with `--perception` (default camera) and the colour detector. Only what is missing is run
(`evaluate_missing`: a finished evaluation of the same suite content, perception, detector,
trials, shift and world is kept), so a killed benchmark run again continues where it
stopped, and a trained run added later is evaluated alone.

`--pretrained` adds the policy shipped with the package (`vgpa eval --pretrained`), in the
world it trained in. `--calibrate none,cup` evaluates every cell once per camera
calibration (`perception.calibrate`; default: none only): a cup-calibrated row is a row of
its own, its drop taken from its own unshifted row. `reports/robustness.json` gives each
evaluation's compute time per control step (perception + decision, wall clock: comparable
only between cells run under the same load of the shared machine; what the calibration
costs is measured interleaved by `benchmarks/camera_calibration.py --cost`).

It then writes `reports/robustness.{md,csv,png}` (as `vgpa report` does: success per method
× shift, the drop from the method's unshifted row, seed intervals for trained methods) and
`reports/robustness.json` (the table, what ran, wall time per evaluation). Timings on a
shared 2-core machine are noisy.
"""

from __future__ import annotations

import argparse
import itertools
import json
import platform
import sys
import time
from pathlib import Path

from vgpa_cli.config import CALIBRATIONS
from vgpa_cli.db.store import Store
from vgpa_cli.errors import VgpaError
from vgpa_cli.evaluation.protocol import evaluate_missing
from vgpa_cli.evaluation.shifts import resolve_shift
from vgpa_cli.reports.robustness import to_markdown, write_robustness
from vgpa_cli.scenarios.io import load_suite
from vgpa_cli.sim.shift import BUILT_IN
from vgpa_cli.suites import short, suite_hash
from vgpa_cli.training.methods import BASELINE_NAMES, METHODS, TRAINED
from vgpa_cli.training.sweep import parse_seeds


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__,
                                 formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--db", default="sqlite:///runs/vgpa.db")
    ap.add_argument("--suite", default="scenarios/test", help="the held-out suite")
    ap.add_argument("--shifts", default=",".join(BUILT_IN),
                    help="comma-separated shift names or TOML files (default: every named "
                    "one); the unshifted evaluation always runs too")
    ap.add_argument("--methods", default="",
                    help="comma-separated baselines and/or trained methods (default: every "
                    "baseline and every finished run's method)")
    ap.add_argument("--seeds", default="",
                    help="keep only trained runs of these seeds (e.g. 0 or 0-2; default: all): "
                    "on 2 cores every named shift × every seed takes hours")
    ap.add_argument("--pretrained", action="store_true",
                    help="also evaluate the policy shipped with the package")
    ap.add_argument("--calibrate", default="none",
                    help="comma-separated camera calibrations to evaluate each cell with: "
                    "none, cup (default: none)")
    ap.add_argument("--trials", type=int, default=3, help="trials per scene")
    ap.add_argument("--perception", default="camera", choices=["camera", "state"])
    ap.add_argument("--detector", default="color")
    ap.add_argument("--out", default="reports")
    args = ap.parse_args(argv)
    try:
        return run(args)
    except VgpaError as e:
        print(f"error: {e}", file=sys.stderr)
        return 2


def run(args) -> int:
    import torch

    torch.set_num_threads(1)  # two cores, shared: the policy's nets need no more
    # everything is validated before the first trial runs
    shifts = [resolve_shift(s.strip()) for s in args.shifts.split(",") if s.strip()]
    wanted = [m.strip() for m in args.methods.split(",") if m.strip()]
    for m in wanted:
        if m not in METHODS:
            raise VgpaError(f"unknown method '{m}' (known: {', '.join(METHODS)})")
    calibrations = list(dict.fromkeys(c.strip() for c in args.calibrate.split(",") if c.strip()))
    for c in calibrations:
        if c not in CALIBRATIONS:
            raise VgpaError(f"unknown --calibrate '{c}' (choose from {', '.join(CALIBRATIONS)})")
        if c != "none" and args.perception != "camera":
            raise VgpaError(f"--calibrate {c} calibrates the camera: it needs --perception "
                            "camera")
    if not calibrations:
        raise VgpaError("--calibrate: give at least one of none, cup")
    if args.pretrained:
        from vgpa_cli.methods.vgpa.pretrained import load_pretrained

        load_pretrained()  # a missing or broken shipped policy fails before any trial
    store = Store(args.db)
    finished = [r for r in store.list_runs() if r.status == "FINISHED"
                and METHODS.get(r.method) is not None and METHODS[r.method].kind == TRAINED]
    baselines = [b for b in BASELINE_NAMES if not wanted or b in wanted]
    if args.pretrained and not wanted:
        baselines = []  # --pretrained alone: the shipped policy, not every baseline too
    seeds = set(parse_seeds(args.seeds)) if args.seeds.strip() else None
    runs = [r for r in finished if (not wanted or r.method in wanted)
            and (seeds is None or r.seed in seeds)]
    scenarios = load_suite(args.suite)
    digest = suite_hash(scenarios)
    print(f"suite {args.suite} (content {short(digest)}, {len(scenarios)} scenes) × "
          f"{args.trials} trials, {args.perception} perception; baselines: "
          f"{', '.join(baselines) or '–'}; runs: "
          f"{', '.join(f'{r.id} ({r.method} s{r.seed})' for r in runs) or '–'}"
          f"{'; the shipped policy' if args.pretrained else ''}; shifts: none, "
          f"{', '.join(s.name for s in shifts)}; calibrate: {', '.join(calibrations)}",
          flush=True)

    t0 = time.perf_counter()
    timings = []
    for spec in [resolve_shift(None), *shifts]:
        label = spec.name or "none"
        jobs = [(b, [], [b], False) for b in baselines]
        jobs += [(f"run {r.id} ({r.method})", [r.id], [], False) for r in runs]
        jobs += [("shipped policy", [], [], True)] if args.pretrained else []
        for (what, run_ids, base, shipped), calibrate in itertools.product(jobs, calibrations):
            cell = f"{what} [calibrate {calibrate}]" if len(calibrations) > 1 else what
            t = time.perf_counter()
            new = evaluate_missing(store, scenarios, args.suite, args.trials, args.perception,
                                   run_ids=run_ids, baselines=base, detector=args.detector,
                                   progress=False, shift=spec, calibrate=calibrate,
                                   pretrained=shipped)
            wall = time.perf_counter() - t
            for eid in new:
                trials = store.trials_frame([eid])
                ok = trials["success"]
                print(f"[{time.perf_counter() - t0:7.0f} s] {label:12s} {cell:36s} "
                      f"evaluation {eid}: {int(ok.sum())}/{len(ok)} = {100 * ok.mean():.1f} % "
                      f"({wall:.0f} s)", flush=True)
                timings.append({"shift": label, "method": what, "calibrate": calibrate,
                                "evaluation": eid, "wall_s": round(wall, 1),
                                "trials": int(len(ok)), "success_rate": float(ok.mean()),
                                "compute_ms_per_step": compute_ms_per_step(trials)})
            if not new:
                print(f"[{time.perf_counter() - t0:7.0f} s] {label:12s} {cell:36s} "
                      "already evaluated", flush=True)

    out = Path(args.out)
    table, paths = write_robustness(store.trials_frame(), out, suite_hash=digest,
                                    perception=args.perception)
    print(to_markdown(table))
    report = {"machine": platform.processor() or platform.machine(), "suite": args.suite,
              "suite_hash": digest, "perception": args.perception, "detector": args.detector,
              "trials_per_scene": args.trials, "shifts": [s.name for s in shifts],
              "baselines": baselines, "runs": [r.id for r in runs],
              "calibrate": calibrations, "pretrained": bool(args.pretrained),
              "wall_s": round(time.perf_counter() - t0, 1), "evaluations": timings,
              "table": table.to_dict("records"),
              "files": [str(p) for p in paths]}
    (out / "robustness.json").write_text(json.dumps(report, indent=2, default=str) + "\n")
    print("wrote " + ", ".join(str(p) for p in [*paths, out / "robustness.json"]))
    return 0


def compute_ms_per_step(trials) -> float:
    """Compute time (perception + decision, wall clock) per control step of an evaluation."""
    return round(1e3 * float(trials["compute_time_s"].sum()) / max(int(trials["steps"].sum()),
                                                                    1), 3)


if __name__ == "__main__":
    raise SystemExit(main())
