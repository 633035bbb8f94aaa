"""Every learner's update against what the CPU can do for it (issue 36).

For each update the project trains with, at its real sizes (the real harvest env's
observation, the nets and batch its method uses), in one run with one learner thread and
then two:

- **the project's update**, as training calls it: `model.train(16, batch)` on a HER buffer
  of recorded transitions (its batches sampled for all 16 steps at once, the compiled loop,
  the torch modules written back) — ms per update;
- **the jitted reference** (`jax_reference.py`: the same networks, batch and losses, a
  textbook optax update scanned 16 to a call on batches already on the device) — ms per
  update, XLA's FLOP count of one update and the GFLOP/s it reaches;
- **eager torch** — the update the project trained with up to ca376f8 (tests/
  reference_updates.py), for the record of what changed.

The three are timed in interleaved rounds (each round times all three once), so the
machine's drift hits them alike; the median over rounds is reported, and the ratio
project / reference is taken per round. Each thread count runs in its own process (XLA's
threads are fixed when it starts).

    python benchmarks/learner_speed.py [--rounds 7] [--only ddpg,td3,...]

Writes reports/learner_speed.json and reports/learner_speed.md; prints the table.
"""

from __future__ import annotations

import argparse
import copy
import json
import os
import subprocess
import sys
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
KINDS = ("ddpg", "td3", "tqc", "tqc-zoo", "sac", "rlpd", "ibrl", "bc", "diol")
STEPS = 16


def _child(threads: int, kinds: list[str], rounds: int) -> list[dict]:
    os.environ["VGPA_LEARNER_THREADS"] = str(threads)
    sys.path.insert(0, str(ROOT))
    import numpy as np
    import torch as th

    th.set_num_threads(threads)
    import jax

    from benchmarks import jax_reference as J
    from tests import reference_updates as ref
    from vgpa_cli.envs import rewards as R
    from vgpa_cli.methods.vgpa.build import build_high, build_low, schedule_for
    from vgpa_cli.rl.jaxrt import jax as configured
    from vgpa_cli.training.build import make_option_env, pick_scenarios
    from vgpa_cli.training.config import preset_config
    from stable_baselines3.common.vec_env import DummyVecEnv

    configured()
    cfg = preset_config("default")
    env = make_option_env(cfg, pick_scenarios("scenarios/train", 4))
    env.reset(seed=0)
    vec = DummyVecEnv([lambda: env])
    space = env.observation_space
    dims = {k: s.shape[0] for k, s in space.spaces.items()}
    actor_in = dims["observation"] + dims["desired_goal"]
    critic_in = sum(dims.values())
    rng = np.random.default_rng(0)

    def fill(model, transitions=20_000, length=30):
        buf = model.replay_buffer
        for t in range(transitions):
            obs = {k: rng.uniform(-1, 1, (1, d)).astype(np.float32) for k, d in dims.items()}
            nxt = {k: rng.uniform(-1, 1, (1, d)).astype(np.float32) for k, d in dims.items()}
            buf.add(obs, nxt, rng.uniform(-1, 1, (1, 5)).astype(np.float32),
                    np.array([-1.0]), np.array([t % length == length - 1]), [{}])
        model.num_timesteps = transitions

    def low(net, batch, cls=None, **extra):
        c = cfg.replace(low={"net": list(net), "batch_size": batch, "buffer_size": 100_000})
        from vgpa_cli.rl.ddpg import PaesDDPG
        m = build_low(c, vec, R.PUSH, schedule_for(c, [0.0, 0.0]), cls or PaesDDPG, **extra)
        fill(m)
        return m

    def dpg_eager(model, **kw):
        """The eager update on a copy of `model` (a copy's buffer has no env: the batch is
        drawn from the original)."""
        from vgpa_cli.rl.fast import unpack

        batch = unpack(model.replay_buffer.columns,
                       model.training_batches(STEPS, model.batch_size)["packed"])
        twin = copy.deepcopy(model)
        kw = {k: (getattr(twin, v) if v in ("il_actor", "start_actor") else v)
              for k, v in kw.items()}
        return lambda: ref.dpg(twin, batch, STEPS, **kw)

    def stochastic_eager(model, quantiles=False):
        from vgpa_cli.rl.fast import unpack

        batch = unpack(model.replay_buffer.columns,
                       model.replay_buffer.sample_steps(STEPS, model.batch_size)["packed"])
        model = copy.deepcopy(model)
        eps = [rng.normal(size=(model.batch_size, 5)).astype(np.float32)
               for _ in range(STEPS)]
        drop = getattr(model, "top_quantiles_to_drop_per_net", 0)
        return lambda: ref.stochastic(model, batch, STEPS, eps, eps, quantiles=quantiles,
                                      drop=drop)

    specs = {}
    if "ddpg" in kinds:
        m = low((64, 64), 256)
        specs["ddpg"] = ("DDPG + HER + PAES (`default`: 64 × 64, batch 256)", m,
                         lambda m=m: m.train(STEPS, 256), dpg_eager(m),
                         J.Shape("dpg", actor_in, critic_in, 5, (64, 64), 256, 1))
    if "td3" in kinds:
        from vgpa_cli.rl.td3 import PaesTD3
        m = low((64, 64), 256, PaesTD3)
        specs["td3"] = ("TD3 + HER + PAES (DDPG's nets, 2 critics)", m,
                        lambda m=m: m.train(STEPS, 256),
                        dpg_eager(m, policy_delay=2),
                        J.Shape("td3", actor_in, critic_in, 5, (64, 64), 256, 2))
    if "tqc" in kinds or "tqc-zoo" in kinds:
        from vgpa_cli.rl.tqc import RL_ZOO_PUSH, build_tqc
        for name, settings, label in (
                ("tqc", None, "TQC + HER (the ladder's: 256 × 256, batch 256)"),
                ("tqc-zoo", RL_ZOO_PUSH, "TQC + HER (rl-zoo3's: 3 × 512, batch 2048)")):
            if name not in kinds:
                continue
            m = build_tqc(cfg.replace(low={"buffer_size": 100_000}), vec, settings)
            fill(m)
            b = m.batch_size
            specs[name] = (label, m, lambda m=m, b=b: m.train(STEPS, b),
                           stochastic_eager(m, quantiles=True),
                           J.Shape("tqc", critic_in, critic_in, 5, tuple(m.policy.net_arch), b, 2,
                                   quantiles=25, drop=2))
    if "sac" in kinds:
        from vgpa_cli.rl.her import HerBuffer
        from vgpa_cli.rl.sac import CompiledSAC
        m = CompiledSAC("MultiInputPolicy", vec, buffer_size=100_000, batch_size=256,
                        learning_starts=0, replay_buffer_class=HerBuffer,
                        policy_kwargs=dict(net_arch=[64, 64]), seed=0, device="cpu")
        fill(m)
        specs["sac"] = ("SAC + HER (64 × 64, 2 critics, batch 256)", m,
                        lambda m=m: m.train(STEPS, 256), stochastic_eager(m),
                        J.Shape("sac", critic_in, critic_in, 5, (64, 64), 256, 2))
    if "rlpd" in kinds:
        from vgpa_cli.rl.rlpd import CRITICS, build_sac_rlpd
        m = build_sac_rlpd(cfg.replace(low={"buffer_size": 100_000}), vec)
        fill(m)
        specs["rlpd"] = (f"RLPD ensemble (SAC, {CRITICS} LayerNorm critics, 64 × 64)", m,
                         lambda m=m: m.train(STEPS, 256), stochastic_eager(m),
                         J.Shape("sac", actor_in, critic_in, 5, (64, 64), 256, CRITICS,
                                 layer_norm=True, pair=2))
    if "ibrl" in kinds:
        from vgpa_cli.rl.ibrl import FineTuneDDPG, FineTunePolicy
        from vgpa_cli.rl.her import HerBuffer
        m = FineTuneDDPG(FineTunePolicy, vec, learning_rate=1e-3, buffer_size=100_000,
                         learning_starts=0, batch_size=256, tau=0.05, gamma=0.98,
                         replay_buffer_class=HerBuffer,
                         policy_kwargs=dict(net_arch=[256, 256, 256]), seed=0, device="cpu",
                         critic_warmup=0, anchor=2.5)
        m.start_from(copy.deepcopy(m.actor.state_dict()), ibrl=True)
        fill(m)
        specs["ibrl"] = ("IBRL fine-tuning (`vgpa-ibrl`: 3 × 256, 2 critics, anchored)", m,
                         lambda m=m: m.train(STEPS, 256),
                         dpg_eager(m, action_l2=0.0, q_pi="mean", il_actor="il_actor",
                                   start_actor="start_actor", anchor=2.5),
                         J.Shape("ibrl", actor_in, critic_in, 5, (256, 256, 256), 256, 2))
    if "bc" in kinds:
        from vgpa_cli.methods.imitation.bc import LabelSet, bc_fit
        m = low((256, 256, 256), 256)
        n_labels = STEPS * 256
        obs = {k: rng.uniform(-1, 1, (n_labels, d)).astype(np.float32) for k, d in dims.items()}
        labels = LabelSet.from_arrays({
            **{f"obs.{k}": v for k, v in obs.items()},
            **{f"next_obs.{k}": v for k, v in obs.items()},
            "actions": rng.uniform(-1, 1, (n_labels, 5)).astype(np.float32),
            "taken": rng.uniform(-1, 1, (n_labels, 5)).astype(np.float32),
            "rewards": np.zeros(n_labels, np.float32), "dones": np.zeros(n_labels, np.float32)})
        x = np.concatenate([obs["observation"], obs["desired_goal"]], 1)
        acts = np.stack(labels.actions)
        e = copy.deepcopy(m)
        orders = [np.random.default_rng(1).permutation(n_labels)]
        specs["bc"] = ("BC / DAgger's fit (`vgpa-dagger`'s actor: 3 × 256, batch 256)", m,
                       lambda m=m, labels=labels: bc_fit(m, labels, epochs=1, batch_size=256),
                       lambda e=e, x=x, acts=acts, orders=orders: ref.bc(e, x, acts, orders,
                                                                        1e-3, 256, False),
                       J.Shape("bc", actor_in, 0, 5, (256, 256, 256), 256))
    if "diol" in kinds:
        from vgpa_cli.policy.observation import HIGH_OBS_DIM
        h = build_high(cfg)
        for t in range(20_000):
            h.store(rng.normal(size=HIGH_OBS_DIM), np.eye(2)[t % 2], t % 2, -1.0,
                    rng.normal(size=HIGH_OBS_DIM), ended=t % 5 == 0, done=t % 9 == 0)
        from vgpa_cli.rl.fast import unpack

        e = copy.deepcopy(h)
        batch = {k: v[..., 0] if v.shape[-1] == 1 and k not in ("obs", "next_obs", "goal") else v
                 for k, v in unpack(e.buffer.columns, e.buffer.sample_steps(
                     STEPS, e.batch_size, np.random.default_rng(2))["packed"]).items()}
        specs["diol"] = (f"DIOL's high level ({' × '.join(map(str, cfg.high.net))}, "
                         f"batch {cfg.high.batch_size})", h, lambda h=h: h.train(STEPS),
                         lambda e=e, batch=batch: ref.diol(e, batch, STEPS),
                         J.Shape("diol", HIGH_OBS_DIM + 2, 0, 2, tuple(cfg.high.net),
                                 cfg.high.batch_size))

    out = []
    for name, (label, _, project, eager, shape) in specs.items():
        params, opt, batch, scanned, _ = J.make(shape)
        key = jax.random.PRNGKey(0)
        state = {"p": params, "o": opt, "k": key}

        def reference(state=state, scanned=scanned, batch=batch):
            p, o, k = scanned(state["p"], state["o"], batch, state["k"])
            jax.block_until_ready(p)
            state.update(p=p, o=o, k=k)

        for fn in (project, reference, eager):  # compile, warm caches
            fn()
        times = {"project": [], "reference": [], "eager": []}
        for _ in range(rounds):
            for which, fn in (("project", project), ("reference", reference), ("eager", eager)):
                t = time.perf_counter()
                fn()
                times[which].append((time.perf_counter() - t) * 1000.0 / STEPS)
        fl = J.flops(shape)
        ratios = [p / r for p, r in zip(times["project"], times["reference"])]
        med = {k: float(np.median(v)) for k, v in times.items()}
        out.append({"update": name, "label": label, "threads": threads,
                    "project_ms": med["project"], "reference_ms": med["reference"],
                    "eager_ms": med["eager"], "ratio": float(np.median(ratios)),
                    "ratio_range": [float(min(ratios)), float(max(ratios))],
                    "eager_over_project": med["eager"] / med["project"],
                    "flop": fl, "reference_gflops": fl / med["reference"] / 1e6,
                    "project_gflops": fl / med["project"] / 1e6, "rounds": rounds})
        print(json.dumps(out[-1]), flush=True)
    return out


def _table(rows: list[dict]) -> str:
    lines = ["| update | threads | project ms | reference ms | project / reference "
             "(min–max) | FLOP / update | reference GFLOP/s | eager torch ms | eager / project |",
             "|---|---:|---:|---:|---|---:|---:|---:|---:|"]
    for r in rows:
        lines.append(
            f"| {r['label']} | {r['threads']} | {r['project_ms']:.3f} | {r['reference_ms']:.3f} "
            f"| **{r['ratio']:.2f}** ({r['ratio_range'][0]:.2f}–{r['ratio_range'][1]:.2f}) "
            f"| {r['flop'] / 1e6:.1f} M | {r['reference_gflops']:.0f} | {r['eager_ms']:.2f} "
            f"| {r['eager_over_project']:.1f}× |")
    return "\n".join(lines)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawTextHelpFormatter)
    ap.add_argument("--rounds", type=int, default=7)
    ap.add_argument("--only", default=",".join(KINDS))
    ap.add_argument("--threads", default="1,2", help="learner thread counts, each a process")
    ap.add_argument("--child", type=int, default=None, help=argparse.SUPPRESS)
    ap.add_argument("--out", default="reports/learner_speed")
    args = ap.parse_args()
    kinds = [k for k in args.only.split(",") if k]
    unknown = set(kinds) - set(KINDS)
    if unknown:
        sys.exit(f"error: unknown update(s) {', '.join(sorted(unknown))} ({', '.join(KINDS)})")
    if args.child is not None:
        _child(args.child, kinds, args.rounds)
        return
    rows: list[dict] = []
    load0 = os.getloadavg()
    for threads in (int(t) for t in args.threads.split(",")):
        run = subprocess.run([sys.executable, __file__, "--child", str(threads), "--only",
                              ",".join(kinds), "--rounds", str(args.rounds)],
                             capture_output=True, text=True, cwd=ROOT)
        if run.returncode:
            sys.exit(run.stderr[-3000:])
        rows += [json.loads(line) for line in run.stdout.splitlines() if line.startswith("{")]
    load = (load0, os.getloadavg())
    table = _table(rows)
    out = ROOT / args.out
    out.parent.mkdir(parents=True, exist_ok=True)
    meta = {"load_before": load[0], "load_after": load[1], "steps_per_call": STEPS,
            "machine": os.uname().nodename, "cpus": os.cpu_count(),
            "when": time.strftime("%Y-%m-%d %H:%M")}
    out.with_suffix(".json").write_text(json.dumps({"meta": meta, "rows": rows}, indent=1))
    out.with_suffix(".md").write_text(
        f"# Learner updates against their jitted reference\n\n{table}\n\n"
        f"{STEPS} updates a call; medians of {args.rounds} interleaved rounds; load average "
        f"{load[0][0]:.2f} before, {load[1][0]:.2f} after.\n")
    print(table)
    print(f"load average {load[0][0]:.2f} → {load[1][0]:.2f}; written {out}.md and .json")


if __name__ == "__main__":
    main()
