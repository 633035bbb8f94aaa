"""The issue-6 benchmark: methods × seeds on one preset, then Fig. 2, Fig. 3 and the claims.

    python benchmarks/sweep.py                                   # 5 methods × 3 seeds, default
    python benchmarks/sweep.py --preset smoke --epochs 4 --episodes 6 --workers 2
    python benchmarks/sweep.py --backend ray
    python benchmarks/sweep.py --eval-perception camera --eval-shifts camera-pose,all

It runs `vgpa sweep`'s machinery (finished runs are skipped, so a re-run resumes), writes the
comparison of `vgpa report` into `--out` (fig2_vgpa_vs_hac.png, fig3_ablation.png,
comparison.md, epochs_to_90.csv, final_success.csv), evaluates every finished run and the two
scripted baselines on the held-out suite that are not evaluated yet (Table I with every
method: table1.md/.csv/.tex; with `--eval-shifts` also under each domain shift, and the
robustness table robustness.md/.csv/.png, camera perception if evaluated), and writes
`sweep.json`: per run its wall time and env steps/s, and each must-hold claim with whether
it held on these runs. Timings on a shared 2-core machine are noisy: compare ratios within
one run of this script.
"""

from __future__ import annotations

import argparse
import json
import platform
import time
from pathlib import Path

from vgpa_cli.db.store import Store
from vgpa_cli.evaluation.protocol import evaluate_missing
from vgpa_cli.evaluation.shifts import resolve_shift
from vgpa_cli.reports.aggregate import curve_area, epochs_to_threshold, final_success
from vgpa_cli.reports.figures import FINAL_EPOCHS, claims, write_comparison
from vgpa_cli.reports.robustness import write_robustness
from vgpa_cli.reports.table1 import to_markdown, write_table1
from vgpa_cli.scenarios.io import load_suite
from vgpa_cli.suites import suite_hash
from vgpa_cli.training.methods import BASELINE_NAMES
from vgpa_cli.training.sweep import parse_methods, parse_seeds, plan_sweep, run_sweep


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__,
                                 formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--methods", default="vgpa,no-vg,no-paes,hac,flat")
    ap.add_argument("--seeds", default="0-2")
    ap.add_argument("--preset", default="default")
    ap.add_argument("--workers", type=int, default=2)
    ap.add_argument("--backend", default="local", choices=["local", "ray"])
    ap.add_argument("--epochs", type=int, help="override the preset's epochs")
    ap.add_argument("--episodes", type=int, help="override the preset's episodes per epoch")
    ap.add_argument("--validation-scenes", type=int, help="override validation scenes")
    ap.add_argument("--observer", choices=["noisy", "state"], help="override the observer")
    ap.add_argument("--db", default="sqlite:///runs/sweep.db")
    ap.add_argument("--runs-dir", default="runs")
    ap.add_argument("--out", default="reports")
    ap.add_argument("--eval-suite", default="scenarios/test",
                    help="held-out suite for Table I (every finished run + the baselines)")
    ap.add_argument("--eval-trials", type=int, default=3,
                    help="trials per test scene (docs/design.md §6: 60 scenes × 3 trials)")
    ap.add_argument("--eval-perception", default="state", help="state, camera or state,camera")
    ap.add_argument("--eval-shifts", default="",
                    help="also evaluate under these domain shifts (comma-separated names or "
                    "TOML files; the robustness table of benchmarks/robustness.py)")
    ap.add_argument("--no-eval", action="store_true", help="skip the Table I evaluations")
    args = ap.parse_args()

    shifts = [resolve_shift(s.strip()) for s in args.eval_shifts.split(",") if s.strip()]
    overrides = {k: v for k, v in (("epochs", args.epochs), ("episodes_per_epoch", args.episodes),
                                    ("validation_scenes", args.validation_scenes),
                                    ("observer", args.observer)) if v is not None}
    Path(args.runs_dir).mkdir(parents=True, exist_ok=True)
    jobs = plan_sweep(parse_methods(args.methods), parse_seeds(args.seeds), args.preset,
                      args.db, args.runs_dir, overrides)
    t0 = time.perf_counter()

    def done(r) -> None:
        print(f"[{time.perf_counter() - t0:7.0f} s] {r.method:8s} s{r.seed} {r.action:8s} "
              f"{r.status:8s} epochs {r.epochs_done} final high {r.final_high_success}",
              flush=True)

    results = run_sweep(jobs, workers=args.workers, backend=args.backend, on_done=done)
    wall = time.perf_counter() - t0

    store = Store(jobs[0].db_url)
    ids = [r.run_id for r in results if r.run_id > 0]
    epochs = store.epochs_frame(ids)
    out = Path(args.out)
    paths = write_comparison(epochs, out)
    final, to90 = final_success(epochs, last=FINAL_EPOCHS), epochs_to_threshold(epochs)
    area = curve_area(epochs)
    if not args.no_eval:  # Table I with every method: only what is not evaluated yet
        scen = load_suite(args.eval_suite)
        perceptions = [p.strip() for p in args.eval_perception.split(",") if p.strip()]
        for perception in perceptions:
            for spec in [resolve_shift(None), *shifts]:
                new = evaluate_missing(store, scen, args.eval_suite, args.eval_trials,
                                       perception, run_ids=ids,
                                       baselines=list(BASELINE_NAMES), shift=spec)
                print(f"Table I, {perception}, shift {spec.name or 'none'}: {len(new)} new "
                      "evaluations", flush=True)
        table, tpaths = write_table1(store.trials_frame(), out)
        paths += tpaths
        if shifts:
            paths += write_robustness(
                store.trials_frame(), out, suite_hash=suite_hash(scen),
                perception="camera" if "camera" in perceptions else perceptions[-1])[1]
        print(to_markdown(table))
    per_run = []
    for r in results:
        ep = epochs[epochs["run_id"] == r.run_id]
        last = ep.sort_values("epoch").tail(1)
        steps = int(last["env_steps_total"].iloc[0]) if not last.empty else 0
        train_wall = float(last["wall_time_s"].iloc[0]) if not last.empty else 0.0
        per_run.append({"method": r.method, "seed": r.seed, "run_id": r.run_id,
                        "action": r.action, "status": r.status, "epochs": r.epochs_done,
                        "env_steps": steps, "train_wall_s": round(train_wall, 1),
                        "env_steps_per_s": round(steps / train_wall, 1) if train_wall else None,
                        "final_high": r.final_high_success})
    report = {"machine": platform.processor() or platform.machine(), "preset": args.preset,
              "overrides": overrides, "backend": args.backend, "workers": args.workers,
              "sweep_wall_s": round(wall, 1), "runs": per_run,
              "final_success": final.to_dict("records"),
              "epochs_to_90": to90.to_dict("records"), "curve_area": area.to_dict("records"),
              "claims": claims(final, to90, area),
              "files": [str(p) for p in paths]}
    (out / "sweep.json").write_text(json.dumps(report, indent=2, default=str) + "\n")
    print((out / "comparison.md").read_text())
    print(f"sweep wall {wall:.0f} s; wrote {out / 'sweep.json'} and "
          + ", ".join(str(p) for p in paths[:2]))


if __name__ == "__main__":
    main()
