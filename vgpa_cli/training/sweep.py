"""Seed sweeps: methods × seeds on one preset, each run in its own process, resumable.

    jobs = plan_sweep(["vgpa", "hac"], [0, 1, 2], "default", db_url="sqlite:///runs/vgpa.db")
    results = run_sweep(jobs, workers=2, backend="local")        # or backend="ray"

A job is (method, seed, preset, overrides, world). Before it trains, the worker looks for a
run of the same method, preset, seed, *resolved config and world* in the database: a
FINISHED one is skipped, an unfinished one (KILLED, FAILED, or RUNNING left behind by a killed sweep) is
resumed from its last checkpoint, none is created. So a sweep started again after a crash runs
only what is missing, and a sweep with a changed config does not mistake old runs for its own.

Every worker opens its own `Store` (its own engine: never shared across processes).
Backends: `local` — a `spawn` process pool, one process per run (`max_tasks_per_child=1`);
`ray` — the same function as Ray tasks (`max_calls=1`: one worker process per run) on
`ray.init(address=...)`, a local instance when no address is given. On a Ray cluster the
database must be one every node reaches (PostgreSQL) and paths must be shared.
"""

from __future__ import annotations

import json
import multiprocessing
import time
from collections.abc import Callable, Sequence
from concurrent.futures import FIRST_COMPLETED, ProcessPoolExecutor, wait
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Any

from vgpa_cli.errors import VgpaError

BACKENDS = ("local", "ray")
UNFINISHED = ("RUNNING", "KILLED", "FAILED")


@dataclass(frozen=True)
class SweepJob:
    """One run of a sweep; everything a fresh process needs, as plain data."""

    method: str
    seed: int
    preset: str
    db_url: str
    runs_dir: str
    overrides: dict[str, Any] = field(default_factory=dict)
    """TrainConfig fields on top of the preset (a config file's contents, --scenarios)."""
    world: dict[str, Any] = field(default_factory=dict)
    """WorldConfig fields of the runs' world (a config file's [world] table)."""

    @property
    def label(self) -> str:
        return f"{self.method} s{self.seed}"


@dataclass(frozen=True)
class JobResult:
    method: str
    seed: int
    run_id: int
    action: str
    """started, resumed or skipped."""
    status: str
    epochs_done: int
    final_high_success: float | None
    wall_s: float


def parse_seeds(text: str) -> list[int]:
    """'0-2' → [0, 1, 2]; '0,3,5' → [0, 3, 5]; '1-2,7' → [1, 2, 7]."""
    seeds: list[int] = []
    try:
        for part in text.split(","):
            part = part.strip()
            if "-" in part:
                lo, hi = (int(x) for x in part.split("-", 1))
                if hi < lo or lo < 0:
                    raise ValueError
                seeds += range(lo, hi + 1)
            elif part:
                if int(part) < 0:
                    raise ValueError
                seeds.append(int(part))
    except ValueError:
        raise VgpaError(f"bad --seeds '{text}' (e.g. 0-2 or 0,3,5)") from None
    if not seeds:
        raise VgpaError(f"bad --seeds '{text}' (e.g. 0-2 or 0,3,5)")
    return sorted(set(seeds))


def parse_methods(text: str) -> list[str]:
    from vgpa_cli.training.methods import TRAINED_NAMES
    methods = [m.strip() for m in text.split(",") if m.strip()]
    unknown = [m for m in methods if m not in TRAINED_NAMES]
    if unknown or not methods:
        raise VgpaError(f"unknown method(s) {', '.join(unknown) or '(none)'} "
                        f"(choose from {', '.join(TRAINED_NAMES)})")
    return list(dict.fromkeys(methods))


def plan_sweep(methods: Sequence[str], seeds: Sequence[int], preset: str, db_url: str,
               runs_dir: str | Path = "runs", overrides: dict[str, Any] | None = None,
               world: dict[str, Any] | None = None,
               claims: dict[str, Any] | None = None) -> list[SweepJob]:
    """The jobs of a sweep, seeds outermost, so an interrupted sweep has every method at the
    first seeds rather than every seed of the first method. Paths are made absolute: a worker
    may start in another directory (Ray). A bad override, a config contradicting a method,
    a missing folder or one holding test scenarios fails here, once, before any job."""
    from vgpa_cli.training.build import pick_scenarios
    from vgpa_cli.training.config import ConfigFile, resolve_world
    from vgpa_cli.training.methods import resolve_settings
    overrides = {k: dict(v) if isinstance(v, dict) else v for k, v in (overrides or {}).items()}
    run = overrides.setdefault("run", {})
    if "scenarios" in run:
        run["scenarios"] = str(Path(run["scenarios"]).resolve())
    cfgs = [resolve_settings(m, preset, ConfigFile(train=overrides, claims=claims or {})).train
            for m in methods]
    resolve_world(world)
    folder = cfgs[0].run.scenarios if cfgs else run.get("scenarios", "scenarios/train")
    if not Path(folder).is_dir():
        raise VgpaError(f"scenario folder not found: {folder} "
                        "(run `vgpa scenarios gen` first)")
    pick_scenarios(folder, 1)
    run.setdefault("scenarios", str(Path(folder).resolve()))
    url = absolute_sqlite(db_url)
    return [SweepJob(m, int(s), preset, url, str(Path(runs_dir).resolve()), overrides,
                     dict(world or {}))
            for s in seeds for m in methods]


def absolute_sqlite(url: str) -> str:
    """A relative SQLite path made absolute (other URLs unchanged)."""
    prefix = "sqlite:///"
    if url.startswith(prefix) and not url.startswith(prefix + "/") and ":memory:" not in url:
        return prefix + str(Path(url[len(prefix):]).resolve())
    return url


def job_settings(job: SweepJob):
    """The job's `RunSettings`: its method's on the preset, the sweep's config on top."""
    from vgpa_cli.training.config import ConfigFile
    from vgpa_cli.training.methods import resolve_settings
    return resolve_settings(job.method, job.preset,
                            ConfigFile(train=job.overrides, world=job.world), seed=job.seed)


def job_config(job: SweepJob):
    return job_settings(job).train


def job_world(job: SweepJob):
    return job_settings(job).world


def find_existing(store, cfg, world=None) -> Any | None:
    """The latest run of this exact resolved config and world (None: the default), if any.

    A stored config that lacks a field `TrainConfig` has gained since counts as having that
    field's default: the convention is that a new field defaults to the behaviour before it
    existed, so adding a knob does not orphan every stored run of a sweep. The same holds for
    the world, and a run stored before worlds were (schema 1) trained in the default one."""
    from vgpa_cli.config import WorldConfig
    from vgpa_cli.training.config import config_from_dict

    def plain(d: dict) -> dict:
        return json.loads(json.dumps(d, default=str))

    def stored(config: dict) -> dict | None:  # either layout; a field it lacks: the default
        try:
            return plain(config_from_dict(config).to_dict())
        except VgpaError:
            return None

    wanted = plain(cfg.to_dict())
    wanted_world = plain((world or WorldConfig()).to_dict())

    def same_world(stored: dict | None) -> bool:
        try:
            return plain(WorldConfig.from_dict(stored).to_dict()) == wanted_world
        except VgpaError:  # a world of fields this code no longer has
            return False

    same = [r for r in store.list_runs() if r.method == cfg.method and r.preset == cfg.preset
            and r.seed == cfg.seed and stored(r.config) == wanted
            and same_world(r.world_config)]
    return same[-1] if same else None


def run_job(job: SweepJob) -> JobResult:
    """Train (or resume, or skip) one job in this process, with its own Store and engine."""
    import torch as th

    from vgpa_cli.db.store import Store
    from vgpa_cli.training.runner import create_run, resume_run, train_run

    th.set_num_threads(1)
    t0 = time.perf_counter()
    store = Store(job.db_url)
    settings = job_settings(job)
    cfg, world = settings.train, settings.world
    found = find_existing(store, cfg, world)
    if found is not None and found.status == "FINISHED":
        action, run_id = "skipped", found.id
    elif found is not None:
        action, run_id = "resumed", found.id
        resume_run(run_id, store)
    else:
        action = "started"
        run_id = create_run(cfg, store, Path(job.runs_dir), world, settings.sources)
        train_run(run_id, store)
    rec = store.get_run(run_id)
    ep = store.epochs_frame([run_id])
    final = float(ep["high_success"].iloc[-1]) if not ep.empty else None
    return JobResult(job.method, job.seed, run_id, action, rec.status, rec.epochs_done, final,
                     time.perf_counter() - t0)


def run_sweep(jobs: Sequence[SweepJob], workers: int = 1, backend: str = "local",
              address: str | None = None,
              on_done: Callable[[JobResult], None] | None = None,
              on_tick: Callable[[], None] | None = None) -> list[JobResult]:
    """Run every job; `on_done` is called as each finishes, `on_tick` about once a second
    (a progress display polls the database there). A job that raises is reported as FAILED
    and the sweep goes on; the run row says FAILED and a later sweep resumes it."""
    if backend not in BACKENDS:
        raise VgpaError(f"unknown backend '{backend}' ({', '.join(BACKENDS)})")
    if workers < 1:
        raise VgpaError("--workers must be ≥ 1")
    if backend == "ray":
        return _run_ray(jobs, workers, address, on_done, on_tick)
    return _run_local(jobs, workers, on_done, on_tick)


def _failed(job: SweepJob, error: BaseException) -> JobResult:
    return JobResult(job.method, job.seed, -1, f"error: {error}", "FAILED", 0, None, 0.0)


def _run_local(jobs, workers, on_done, on_tick) -> list[JobResult]:
    ctx = multiprocessing.get_context("spawn")  # no engine, torch pool or PyBullet across fork
    results: list[JobResult] = []
    with ProcessPoolExecutor(max_workers=workers, mp_context=ctx,
                             max_tasks_per_child=1) as pool:
        pending = {pool.submit(run_job, j): j for j in jobs}
        while pending:
            done, _ = wait(pending, timeout=1.0, return_when=FIRST_COMPLETED)
            for fut in done:
                job = pending.pop(fut)
                try:
                    res = fut.result()
                except Exception as e:  # noqa: BLE001 - one failed run must not stop the sweep
                    res = _failed(job, e)
                results.append(res)
                if on_done:
                    on_done(res)
            if on_tick:
                on_tick()
    return results


def _run_ray(jobs, workers, address, on_done, on_tick) -> list[JobResult]:
    try:
        import ray
    except ImportError:
        raise VgpaError("the ray backend needs Ray: pip install 'vgpa[ray]'") from None
    started_here = not ray.is_initialized()
    if started_here:
        if address:
            ray.init(address=address, log_to_driver=False)
        else:  # a local instance sized to --workers
            ray.init(num_cpus=workers, include_dashboard=False, log_to_driver=False)
    remote = ray.remote(num_cpus=1, max_calls=1)(run_job)
    refs = {remote.remote(j): j for j in jobs}
    results: list[JobResult] = []
    try:
        while refs:
            ready, _ = ray.wait(list(refs), num_returns=1, timeout=1.0)
            for ref in ready:
                job = refs.pop(ref)
                try:
                    res = ray.get(ref)
                except Exception as e:  # noqa: BLE001
                    res = _failed(job, e)
                results.append(res)
                if on_done:
                    on_done(res)
            if on_tick:
                on_tick()
    finally:
        if started_here:
            ray.shutdown()
    return results


def summary_rows(results: Sequence[JobResult]) -> list[dict[str, Any]]:
    return [asdict(r) for r in sorted(results, key=lambda r: (r.method, r.seed))]
