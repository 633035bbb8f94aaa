"""Train VGPA with a preset (default: `default`), evaluate it on the held-out test suite in both
perception modes beside direct picking, and measure the trainer's throughput.

Figures written to `reports/train_vgpa.json` and `reports/train_vgpa.md`:

- training wall time (goal ≤ 45 min on this 2-core machine, shared with other work);
- the validation curve (high- and low-level success per epoch) and the episodes needed to
  first reach 90 % and 97 % (the paper's budget: 30,000 episodes);
- test-suite success per level with `--perception state` (goal ≥ 97 %) and `camera`
  (goal ≥ 90 %), and direct picking's on the same trials (VGPA should be at or above it at
  every level);
- env steps/s of Algorithm 1's loop against plain SB3 DDPG+HER `learn()` on the same option
  env with the same update ratio, interleaved in one process (goal ratio ≥ 0.9).

    python benchmarks/train_vgpa.py [--preset default] [--seed 0] [--trials 1]
        [--run RUN_ID  (skip training, evaluate that run)] [--throughput-steps 3000]
        [--config FILE (TrainConfig overrides)] [--db URL] [--out reports/train_vgpa]

It also evaluates the trained low level under two other option schedules (vision-guided,
grasp only) to show what the high level costs and what the low level can do.
"""

from __future__ import annotations

import argparse
import json
import math
import time
from pathlib import Path

import numpy as np

import vgpa_cli  # noqa: F401
from vgpa_cli.teachers.baselines import make_baseline
from vgpa_cli.config import WorldConfig
from vgpa_cli.db.store import Store
from vgpa_cli.evaluation.perception import make_env
from vgpa_cli.evaluation.protocol import evaluate
from vgpa_cli.perception.roi import obstacles_in_roi, obstacles_in_way
from vgpa_cli.reports.table1 import level_summary, wilson_interval
from vgpa_cli.scenarios.io import load_suite
from vgpa_cli.methods.vgpa.build import build_agent
from vgpa_cli.training.config import config_from_dict
from vgpa_cli.methods.vgpa.episode import optimise, run_episode
from vgpa_cli.training.methods import controller_for_run, resolve_settings
from vgpa_cli.training.runner import run_world, start_run

LEVELS = ("slight", "moderate", "dense", "all")


# ---------------------------------------------------------------------------- throughput
def trainer_rate(cfg, steps: int, world=None) -> float:
    """Env steps/s of Algorithm 1's episode loop (PAES acting, both buffers, DDPG and DIOL
    updates after each episode), after the warm-up."""
    agent = build_agent(cfg, world)
    rng = np.random.default_rng(0)

    def run(n: int) -> int:
        done = 0
        while done < n:
            scene = agent.train_scenes[int(rng.integers(len(agent.train_scenes)))]
            r = run_episode(agent, scene, False, 0.2, rng)
            optimise(agent, r)
            done += r.steps
        return done

    run(cfg.low.learning_starts)
    t0 = time.perf_counter()
    n = run(steps)
    return n / (time.perf_counter() - t0)


def sb3_rate(cfg, steps: int, world=None) -> float:
    """Env steps/s of plain SB3 DDPG + HER `learn()` on the same option env, same nets,
    batch and update ratio (train_freq k steps, k·ratio gradient steps)."""
    from stable_baselines3 import DDPG, HerReplayBuffer
    from stable_baselines3.common.noise import NormalActionNoise

    from vgpa_cli.training.build import make_option_env, pick_scenarios

    agent_env = make_option_env(cfg, pick_scenarios(cfg.run.scenarios, cfg.run.n_scenarios),
                                world=world)
    freq = 4
    model = DDPG("MultiInputPolicy", agent_env, learning_rate=cfg.low.lr,
                 buffer_size=cfg.low.buffer_size, learning_starts=cfg.low.learning_starts,
                 batch_size=cfg.low.batch_size, tau=cfg.low.tau, gamma=cfg.low.gamma,
                 train_freq=freq, gradient_steps=max(1, round(freq * cfg.low.update_ratio)),
                 action_noise=NormalActionNoise(np.zeros(5), np.full(5, cfg.low.gaussian_sigma)),
                 replay_buffer_class=HerReplayBuffer,
                 replay_buffer_kwargs=dict(n_sampled_goal=cfg.low.n_sampled_goal),
                 policy_kwargs=dict(net_arch=list(cfg.low.net)), seed=0, verbose=0,
                 device="cpu")
    model.learn(cfg.low.learning_starts)
    t0 = time.perf_counter()
    model.learn(steps, reset_num_timesteps=False)
    return steps / (time.perf_counter() - t0)


def throughput(cfg, steps: int, rounds: int = 2, world=None) -> dict:
    # a smaller buffer for both (same for both): a 1e6 HER buffer is ~0.5 GB per build
    cfg = cfg.replace(low={"buffer_size": 100_000})
    ours, theirs = [], []
    for _ in range(rounds):  # interleaved, so the machine's noise hits both alike
        ours.append(trainer_rate(cfg, steps, world))
        theirs.append(sb3_rate(cfg, steps, world))
    o, t = float(np.median(ours)), float(np.median(theirs))
    return {"trainer_steps_per_s": round(o, 1), "sb3_learn_steps_per_s": round(t, 1),
            "ratio": round(o / t, 3), "steps_per_round": steps, "rounds": rounds,
            "update_ratio": cfg.low.update_ratio, "trainer_rounds": [round(x, 1) for x in ours],
            "sb3_rounds": [round(x, 1) for x in theirs]}


# ---------------------------------------------------------------------------- evaluation
def evaluate_all(store: Store, run_id: int, suite: Path, trials: int) -> dict:
    scenes = load_suite(suite)
    rec = store.get_run(run_id)
    out: dict = {}
    for perception in ("state", "camera"):
        for method, controller, rid, world in (
                (rec.method, controller_for_run(rec), run_id, run_world(rec)),
                ("direct", make_baseline("direct"), None, WorldConfig()),
                ("scripted-push", make_baseline("scripted-push"), None, WorldConfig())):
            env = make_env(scenes, perception, "color", world=world)
            t0 = time.perf_counter()
            eid = evaluate(controller, scenes, trials, perception, store, method, run_id=rid,
                           suite=str(suite), detector="color", progress=False, env=env)
            env.close()
            summ = level_summary(store.trials_frame([eid]))
            out[f"{method}/{perception}"] = {
                "evaluation_id": eid, "eval_wall_s": round(time.perf_counter() - t0, 1),
                **{r.level: round(float(r.success_rate), 4) for r in summ.itertuples()}}
            print(f"{method:13s} {perception:6s} " + "  ".join(
                f"{lvl} {out[f'{method}/{perception}'].get(lvl, math.nan):.1%}"
                for lvl in LEVELS), flush=True)
    return out


def diagnose(store: Store, run_id: int, suite: Path, trials: int) -> dict:
    """What limits the method: the same trained low level with its options taken from π^H
    (the method), from the vision-guided module (push while the ROI holds an obstacle), or
    grasp only (learned direct picking); ground-truth state, the test trials. Per schedule:
    success per level, failure reasons, pushes run and the share that reached Eq. 8's band.
    Kept out of the results database (an in-memory one): these are not methods."""
    import dataclasses

    scenes = load_suite(suite)
    rec = store.get_run(run_id)
    base = controller_for_run(rec)
    scratch = Store("sqlite://")
    out: dict = {}
    env = make_env(scenes, "state", None, world=run_world(rec))
    for schedule in ("policy", "vision", "grasp"):
        controller = dataclasses.replace(base, schedule=schedule)
        pushes = reached = grasps_clear = captured_clear = 0
        clear_at: list[bool] = []  # per option of the trial: the true ROI clear when it began
        choose = controller.choose

        def choosing(env, obs, choose=choose):  # measurement only: the choice is untouched
            clear_at.append(bool(env.subgoals()[0]))
            return choose(env, obs)

        controller.choose = choosing  # type: ignore[method-assign]
        choices = {"empty": [0, 0], "deflected": [0, 0]}
        """π^H's choices at states whose perceived ROI is empty / holds obstacles but none in
        the grasp's way: (choices, pushes); trials with such a push: `*_trials`."""
        pushed_when: dict[str, bool] = {}
        inner = controller.choose

        def watching(env, obs, inner=inner):  # measurement only
            option = inner(env, obs)
            p = env.perceived
            roi = obstacles_in_roi(p.target, p.obstacles, env.cfg.task)
            way = obstacles_in_way(p.target, p.obstacles, env.cfg.task)
            kind = "empty" if not roi else "deflected" if not way else None
            if kind:
                choices[kind][0] += 1
                choices[kind][1] += int(option == 0)
                pushed_when[kind] = pushed_when.get(kind, False) or option == 0
            return option

        controller.choose = watching  # type: ignore[method-assign]
        trials_with = {"empty": [0, 0], "deflected": [0, 0]}
        start: dict[str, bool] = {}
        begin = controller.begin_trial
        need = {"roi": [0, 0], "way": [0, 0]}  # trials (starting so, of them with a push)

        def beginning(env, begin=begin):  # measurement only: what the start holds, perceived
            p = env.perceived
            start["roi"] = bool(obstacles_in_roi(p.target, p.obstacles, env.cfg.task))
            start["way"] = bool(obstacles_in_way(p.target, p.obstacles, env.cfg.task))
            begin(env)

        controller.begin_trial = beginning  # type: ignore[method-assign]

        def count(_result, c=controller) -> None:
            nonlocal pushes, reached, grasps_clear, captured_clear
            for kind in trials_with:
                if kind in pushed_when:
                    trials_with[kind][0] += 1
                    trials_with[kind][1] += int(pushed_when[kind])
            pushed_when.clear()
            pushed = any(o.option == 0 for o in c.options)
            for key in need:
                if start[key]:
                    need[key][0] += 1
                    need[key][1] += int(pushed)
            pushes += sum(o.option == 0 for o in c.options)
            reached += sum(o.option == 0 and o.achieved for o in c.options)
            for o, clear in zip(c.options, clear_at):
                if o.option == 1 and clear:
                    grasps_clear += 1
                    captured_clear += int(o.achieved)
            clear_at.clear()

        eid = evaluate(controller, scenes, trials, "state", scratch, f"vgpa[{schedule}]",
                       suite=str(suite), progress=False, env=env, on_trial=count)
        trials_df = scratch.trials_frame([eid])
        summ = level_summary(trials_df)
        wins, n = int(trials_df["success"].sum()), len(trials_df)
        out[schedule] = {
            **{r.level: round(float(r.success_rate), 4) for r in summ.itertuples()},
            "ci95": [round(x, 4) for x in wilson_interval(wins, n)],
            "choices_empty_roi": choices["empty"], "choices_deflected_only": choices["deflected"],
            "trials_choosing_on_empty_roi": trials_with["empty"],
            "trials_choosing_on_deflected_only": trials_with["deflected"],
            "failures": {str(k): int(v) for k, v in
                         trials_df["failure_reason"].dropna().value_counts().items()},
            "pushes": pushes, "pushes_reaching_band": reached,
            "grasps_on_clear_roi": grasps_clear, "clear_grasps_capturing": captured_clear,
            # issue 20: the trials whose start holds an obstacle in the perceived ROI (or in
            # the grasp's way, under `chain`) and, of them, those the schedule pushed in
            "roi_start_trials": need["roi"][0], "roi_start_pushed": need["roi"][1],
            "way_start_trials": need["way"][0], "way_start_pushed": need["way"][1]}
        print(f"schedule {schedule:6s} " + "  ".join(
            f"{lvl} {out[schedule].get(lvl, math.nan):.1%}" for lvl in LEVELS)
            + f"  pushes {pushes} (sub-goal reached {reached})  grasps on a clear ROI "
            f"{grasps_clear} (captured {captured_clear})  failures {out[schedule]['failures']}"
            f"  pushed in {need['roi'][1]}/{need['roi'][0]} trials starting with an ROI "
            f"obstacle, {need['way'][1]}/{need['way'][0]} with one in the grasp's way; "
            f"pushes chosen on an empty ROI {choices['empty'][1]}/{choices['empty'][0]}, "
            f"with only deflected obstacles {choices['deflected'][1]}/{choices['deflected'][0]}",
            flush=True)
    env.close()
    return out


def curve(store: Store, run_id: int) -> list[dict]:
    ep = store.epochs_frame([run_id])
    return [{"epoch": int(r.epoch), "episodes": int(r.episodes_total),
             "env_steps": int(r.env_steps_total), "high": round(float(r.high_success), 3),
             "low": round(float(r.low_success), 3), "vg": int(r.vg_episodes),
             "wall_s": round(float(r.wall_time_s), 1)} for r in ep.itertuples()]


def write_markdown(path: Path, result: dict) -> None:
    lines = [f"# VGPA training benchmark ({result['preset']} preset, seed {result['seed']})",
             "", f"- training wall time: {result['train_wall_s'] / 60:.1f} min "
             f"(goal ≤ 45 min); {result['episodes']} episodes, {result['env_steps']} env steps",
             f"- episodes to first reach 90 % / 97 % validation success: "
             f"{result['first_reached']['0.9']} / {result['first_reached']['0.97']} "
             "(paper budget 30,000)"]
    if "throughput" in result:
        th_ = result["throughput"]
        lines.append(f"- trainer {th_['trainer_steps_per_s']} env steps/s vs plain SB3 "
                     f"DDPG+HER learn() {th_['sb3_learn_steps_per_s']}: ratio "
                     f"{th_['ratio']} (goal ≥ 0.9)")
    lines += ["", "| method / perception | " + " | ".join(LEVELS) + " |",
              "|---|" + "---|" * len(LEVELS)]
    for key, v in result.get("test", {}).items():
        lines.append(f"| {key} | " + " | ".join(
            f"{100 * v[lvl]:.1f} %" if lvl in v else "–" for lvl in LEVELS) + " |")
    if "schedules" in result:
        lines += ["", "What limits it — the same low level with its options from π^H (the "
                  "method), the vision-guided module, or grasp only (state perception, test "
                  "trials):", "",
                  "| suite | schedule | " + " | ".join(LEVELS) + " | 95 % CI (all) | pushes "
                  "(sub-goal reached) | grasps begun on a clear ROI (captured) | trials "
                  "pushed: ROI obstacle at start / in the grasp's way | pushes chosen: empty "
                  "ROI / only deflected obstacles | failures |",
                  "|---|---|" + "---|" * (len(LEVELS) + 6)]
        for suite, schedules in (("test", result["schedules"]),
                                 ("val", result.get("schedules_val", {}))):
            for key, v in schedules.items():
                fails = ", ".join(f"{k} {n}" for k, n in v["failures"].items()) or "–"
                ci = v.get("ci95")
                lines.append(f"| {suite} | {key} | " + " | ".join(
                    f"{100 * v[lvl]:.1f} %" if lvl in v else "–" for lvl in LEVELS)
                    + (f" | [{100 * ci[0]:.1f}, {100 * ci[1]:.1f}]" if ci else " | –")
                    + f" | {v['pushes']} ({v['pushes_reaching_band']}) | "
                    f"{v['grasps_on_clear_roi']} ({v['clear_grasps_capturing']}) | "
                    f"{v.get('roi_start_pushed', '–')}/{v.get('roi_start_trials', '–')} · "
                    f"{v.get('way_start_pushed', '–')}/{v.get('way_start_trials', '–')} | "
                    + "{1}/{0} · {3}/{2}".format(*v.get("choices_empty_roi", ["–", "–"]),
                                                 *v.get("choices_deflected_only", ["–", "–"]))
                    + f" | {fails} |")
    lines += ["", "| epoch | episodes | env steps | high | low | D | wall s |",
              "|---|---|---|---|---|---|---|"]
    for r in result["curve"]:
        lines.append(f"| {r['epoch']} | {r['episodes']} | {r['env_steps']} | {r['high']:.2f} "
                     f"| {r['low']:.2f} | {r['vg']} | {r['wall_s']} |")
    lines += ["", "Timings on a noisy 2-core machine shared with other work: compare ratios.", ""]
    path.write_text("\n".join(lines))


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawTextHelpFormatter)
    ap.add_argument("--preset", default="default")
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--method", default="vgpa",
                    help="vgpa, an ablation (no-vg, no-paes) or a named extension (vgpa-demo, "
                         "vgpa-dagger)")
    ap.add_argument("--config", default=None, help="JSON/TOML TrainConfig overrides (and a "
                                                   "[world] table), or inline JSON")
    ap.add_argument("--db", default="sqlite:///runs/bench.db")
    ap.add_argument("--suite", default="scenarios/test",
                    help="the reported rows' suite (read for the report only)")
    ap.add_argument("--val-suite", default="scenarios/val",
                    help="where choices are made: the schedules' diagnosis is also run here "
                         "('' to skip)")
    ap.add_argument("--trials", type=int, default=3)
    ap.add_argument("--run", type=int, default=None, help="evaluate this run (with its own config), do not train")
    ap.add_argument("--diagnose-only", action="store_true",
                    help="with --run: only the option-schedule diagnosis (writes nothing to "
                         "the database, so a sweep's Table I stays as it is)")
    ap.add_argument("--schedules-only", action="store_true",
                    help="after training, only the schedules' diagnosis (state, val and test): "
                         "no Table I evaluations (comparing high levels over one low level)")
    ap.add_argument("--throughput-steps", type=int, default=3000,
                    help="steps per throughput round (0: skip)")
    ap.add_argument("--out", default="reports/train_vgpa")
    args = ap.parse_args()
    store = Store(args.db)
    if args.run is None:
        settings = resolve_settings(args.method, args.preset, args.config, seed=args.seed)
        cfg, world = settings.train, settings.world
    else:  # the run's own config and world (the flags' would misreport it, and its throughput)
        rec = store.get_run(args.run)
        cfg, world = config_from_dict(rec.config), run_world(rec)
    result: dict = {"preset": cfg.preset, "seed": cfg.seed, "config": cfg.to_dict()}
    out = Path(args.out)
    out.parent.mkdir(parents=True, exist_ok=True)
    if args.run is None:
        t0 = time.perf_counter()
        run_id = start_run(cfg, store, world=world, sources=settings.sources)
        result["train_wall_s"] = round(time.perf_counter() - t0, 1)
    else:
        run_id = args.run
        ep = store.epochs_frame([run_id])
        result["train_wall_s"] = round(float(ep["wall_time_s"].iloc[-1]), 1)
    rec = store.get_run(run_id)
    result.update(run_id=run_id, run_name=rec.name, episodes=rec.episodes_done,
                  env_steps=rec.env_steps, curve=curve(store, run_id))
    last = store.epochs_frame([run_id]).iloc[-1]
    result["first_reached"] = json.loads(last["extra"])["first_reached"]
    out.with_suffix(".json").write_text(json.dumps(result, indent=2) + "\n")  # partial
    if args.diagnose_only and args.run is None:
        raise SystemExit("error: --diagnose-only needs --run RUN_ID")
    if not (args.diagnose_only or args.schedules_only):
        result["test"] = evaluate_all(store, run_id, Path(args.suite), args.trials)
        out.with_suffix(".json").write_text(json.dumps(result, indent=2) + "\n")
    if args.val_suite:
        result["schedules_val"] = diagnose(store, run_id, Path(args.val_suite), args.trials)
        out.with_suffix(".json").write_text(json.dumps(result, indent=2) + "\n")
    result["schedules"] = diagnose(store, run_id, Path(args.suite), args.trials)
    out.with_suffix(".json").write_text(json.dumps(result, indent=2) + "\n")
    if args.throughput_steps > 0 and not (args.diagnose_only or args.schedules_only):  # last: the trained run's figures are safe by then
        result["throughput"] = throughput(cfg, args.throughput_steps, world=world)
        print("throughput", result["throughput"], flush=True)
    out.with_suffix(".json").write_text(json.dumps(result, indent=2) + "\n")
    write_markdown(out.with_suffix(".md"), result)
    print(f"wrote {out}.json and {out}.md")


if __name__ == "__main__":
    main()
