"""The evaluation protocol: every method, the same trials, the same held-out scenes.

A `Controller` acts in `vgpa/StrawberryHarvest-v0` through the 5-D action interface and sees
the world only through what the env perceives (`obs`, `env.perceived`,
`env.vision_guided_option()`), never `env.world_state`. `evaluate` runs every scene × trial:

- trial k of scene s resets with `trial_seed(s, k)`, so every method starts from the identical
  world and draws the identical perception noise;
- compute time = the observer's measured perception time + the wall time spent in `act`;
  harvest time = simulated time to the end of the trial + compute time; a planner that
  searches (the privileged `oracle`) reports its search time apart (`search_time_s`), and
  that time is not compute time;
- each trial is written in its own short transaction, so a killed eval keeps what it wrote;
- an evaluation records what its rows are keyed by in Table I: the suite's content hash
  and split, perception, detector and weights, domain shift, and the world it ran in;
- under a domain shift (`evaluation.shifts`) trial k of scene s draws its world from the same
  seed, so a (scene, trial, shift) triple is one world for every method; each trial stores
  its draw (`shift_sample`), the evaluation the shift's name and resolved distribution.
"""

from __future__ import annotations

import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Protocol

import numpy as np

from vgpa_cli.config import WorldConfig
from vgpa_cli.db.store import Store
from vgpa_cli.errors import VgpaError
from vgpa_cli.evaluation.parallel import trial_map
from vgpa_cli.evaluation.shifts import ShiftSpec, resolve_shift, shift_digest
from vgpa_cli.scenarios.model import Scenario
from vgpa_cli.sim.shift import Shift
from vgpa_cli.suites import refuse_choice_on_held_out, suite_hash, suite_split


class Controller(Protocol):
    """A policy under evaluation (scripted baseline or trained agent).

    A controller that searches plans may have a `search_time` attribute: the seconds its
    search took in the current trial (reset by `begin_trial`). It is recorded as the trial's
    `search_time_s` and taken out of its compute time. A controller that keeps records of
    its options may have `end_trial(info)`: called with the last step's info, so its last
    option's record is closed (the option hierarchy's diagnosis reads it)."""

    name: str

    def begin_trial(self, env) -> None:
        """A new trial has been reset in `env`; forget anything from the last one."""

    def act(self, env, obs: dict[str, np.ndarray]) -> np.ndarray:
        """The next 5-D action; may call `env.set_option(...)`."""


@dataclass(frozen=True)
class TrialResult:
    scenario_id: str
    level: str
    trial: int
    success: int
    failure_reason: str | None
    sim_time_s: float
    compute_time_s: float
    """Perception + decision wall time, without any plan search."""
    steps: int
    search_time_s: float | None = None
    """A planner's search time (the controller's `search_time`); None for a controller
    without one."""
    shift_sample: dict[str, Any] | None = None
    """The trial's draw of the domain shift (`ShiftSample.to_dict()`); None without one."""
    calibration: dict[str, Any] | None = None
    """What the camera's self-calibration found (`Calibration.record()`); None without."""

    @property
    def harvest_time_s(self) -> float:
        return self.sim_time_s + self.compute_time_s

    def row(self) -> dict[str, Any]:
        return {"scenario_id": self.scenario_id, "level": self.level, "trial": self.trial,
                "success": self.success, "failure_reason": self.failure_reason,
                "harvest_time_s": self.harvest_time_s, "sim_time_s": self.sim_time_s,
                "compute_time_s": self.compute_time_s, "steps": self.steps,
                "search_time_s": self.search_time_s, "shift_sample": self.shift_sample,
                "calibration": self.calibration}


PRETRAINED = "pretrained"
"""How a shipped policy's evaluations are named: `<method>[pretrained]`, its own Table I row
(the privilege label and method record follow the part before the bracket)."""


def pretrained_name(method: str) -> str:
    return f"{method}[{PRETRAINED}]"


def trial_seed(scenario: Scenario, trial: int) -> int:
    """The reset seed of trial `trial` on `scenario`: a function of the scene and the trial
    index only, never of the method, so all methods meet the same world and noise."""
    return int(np.random.SeedSequence([int(scenario.seed), int(trial)]).generate_state(1)[0])


def run_trial(env, controller: Controller, scenario: Scenario, trial: int,
              on_step: Callable[[int], None] | None = None) -> TrialResult:
    """One harvest trial of `controller` on `scenario` (the env's step limit ends it).
    `on_step(k)` is called after the reset (k = 0) and after every step k (a GIF grabs its
    frames there); its time does not count as compute time."""
    base = env.unwrapped
    obs, info = env.reset(seed=trial_seed(scenario, trial), options={"scenario": scenario})
    if on_step is not None:
        on_step(0)
    act_time = 0.0
    t0 = time.perf_counter()
    controller.begin_trial(base)
    act_time += time.perf_counter() - t0
    steps = 0
    while True:
        t0 = time.perf_counter()
        action = controller.act(base, obs)
        act_time += time.perf_counter() - t0
        obs, _, terminated, truncated, info = env.step(action)
        steps += 1
        if on_step is not None:
            on_step(steps)
        if terminated or truncated:
            break
    end = getattr(controller, "end_trial", None)
    if end is not None:  # a controller that keeps records closes its last one (not timed)
        end(info)
    success = bool(info["harvest_success"])
    search = getattr(controller, "search_time", None)
    search_s = None if search is None else float(search)
    drawn = getattr(base, "shift_sample", None) if getattr(base, "shift", None) else None
    calibrated = getattr(base.observer, "calibration_record", None)
    return TrialResult(scenario_id=scenario.id, level=scenario.level, trial=trial,
                       success=int(success),
                       failure_reason=None if success else (info["failure_reason"] or "timeout"),
                       sim_time_s=float(info["sim_time"]),
                       compute_time_s=float(base.compute_time) + max(0.0,
                                                                     act_time - (search_s or 0.0)),
                       steps=steps, search_time_s=search_s,
                       shift_sample=None if drawn is None else drawn.to_dict(),
                       calibration=None if calibrated is None else calibrated())


def evaluate(controller: Controller, scenarios: Sequence[Scenario], trials: int,
             perception: str, store: Store, method: str, run_id: int | None = None,
             suite: str = "", detector: str | None = None, progress: bool = True,
             env=None, on_trial: Callable[[TrialResult], None] | None = None, *,
             weights: str | Path | None = None, world: WorldConfig | None = None,
             shift: ShiftSpec | Shift | str | Path | None = None, workers: int = 1,
             purpose: str | None = None) -> int:
    """Run `controller` on every scene × `trials`, write one evaluation and its trials, and
    return the evaluation id. With `workers` > 1 the trials run in that many forked workers
    (`evaluation.parallel`; 0: one per core) with the same outcomes, written in order as they
    come; `on_trial` then sees each result, not the controller's state after it. `purpose`
    says what the evaluation was made to choose, when it was (a seed, an arm, a setting:
    `suites.is_choice`), and such an evaluation refuses a held-out scene before anything
    runs (`suites.refuse_choice_on_held_out`). `env` defaults to a harvest env on
    `scenarios` in `world` with
    the observer of `perception` (and `detector`, `weights` for the camera) and the domain
    `shift` (a built-in name, a TOML file, a `Shift`; None or '' for none); a given `env`
    must draw from that same shift. The evaluation records the world of the env it ran in
    and the shift's name and resolved distribution."""
    from vgpa_cli.evaluation.perception import make_env, weights_hash

    refuse_choice_on_held_out(scenarios, purpose)
    spec = resolve_shift(shift)
    own = env is None
    env = env or make_env(scenarios, perception, detector, weights, world, spec.shift)
    _check_env_shift(env, spec)
    camera = perception == "camera"
    eval_id = store.create_evaluation(
        method=method, suite=suite, perception=perception, trials_per_scene=trials,
        run_id=run_id, detector=detector if camera else None,
        weights=weights_hash(weights) if camera else None, suite_hash=suite_hash(scenarios),
        suite_split=suite_split(scenarios), shift=spec.name, shift_params=spec.params,
        world_config=env.unwrapped.cfg.to_dict(),
        calibrate=env.unwrapped.cfg.perception.label() if camera else "none",
        purpose=purpose)
    jobs = [(s, k) for s in scenarios for k in range(trials)]
    try:
        with _progress(progress, f"{method} · {perception}", len(jobs)) as advance:
            for result in trial_map(lambda job: run_trial(env, controller, *job), jobs,
                                    workers):
                store.add_trial(eval_id, **result.row())
                if on_trial is not None:
                    on_trial(result)
                advance(result)
    finally:
        if own:
            env.close()
    store.finish_evaluation(eval_id)
    return eval_id


def _check_env_shift(env, spec: ShiftSpec) -> None:
    """An evaluation must record the shift its env really draws from."""
    drawn = getattr(env.unwrapped, "shift", None)
    if (drawn is None) != (spec.shift is None) or (
            drawn is not None and resolve_shift(drawn).digest != spec.digest):
        raise VgpaError(f"the env draws from shift '{resolve_shift(drawn).name or 'none'}' "
                        f"but the evaluation is of '{spec.name or 'none'}'")


class _progress:
    """A rich progress bar with a running success count (silent when `enabled` is False)."""

    def __init__(self, enabled: bool, label: str, total: int) -> None:
        self.enabled, self.label, self.total = enabled, label, total
        self.done = self.ok = 0

    def __enter__(self):
        if not self.enabled:
            return lambda result: None
        from rich.progress import (
            BarColumn, MofNCompleteColumn, Progress, TextColumn, TimeElapsedColumn,
            TimeRemainingColumn,
        )
        self.bar = Progress(TextColumn("{task.description}"), BarColumn(), MofNCompleteColumn(),
                            TextColumn("{task.fields[rate]}"), TimeElapsedColumn(),
                            TimeRemainingColumn())
        self.bar.__enter__()
        self.task = self.bar.add_task(self.label, total=self.total, rate="")

        def advance(result: TrialResult) -> None:
            self.done += 1
            self.ok += result.success
            self.bar.update(self.task, advance=1,
                            rate=f"success {self.ok}/{self.done}")
        return advance

    def __exit__(self, *exc) -> None:
        if self.enabled:
            self.bar.__exit__(*exc)


def evaluate_missing(store: Store, scenarios: Sequence[Scenario], suite: str, trials: int,
                     perception: str, run_ids: Sequence[int] = (),
                     baselines: Sequence[str] = (), detector: str | None = "color",
                     progress: bool = True,
                     shift: ShiftSpec | Shift | str | Path | None = None,
                     calibrate: str | None = None, pretrained: bool = False,
                     workers: int = 1, purpose: str | None = None) -> list[int]:
    """Evaluate every finished run of `run_ids`, every baseline of `baselines` and, with
    `pretrained`, the policy shipped with the package, where it has no finished evaluation
    of its own on this suite yet — the same content (`suite_hash`), perception, detector,
    trials per scene, domain `shift` (by name and distribution; None for none), and its own
    world (a run's: the one it trained in; a baseline's: the default; the shipped policy's:
    the one it trained in) with the camera's self-calibration `calibrate` (None: the
    world's own) — and return the new evaluation ids. What is already evaluated is left
    alone, so a sweep's Table I step (and the robustness benchmark) resumes like training
    does; an evaluation killed half-way stays unfinished and is done again. `workers` and
    `purpose` are `evaluate`'s."""
    from vgpa_cli.evaluation.perception import make_env

    spec = resolve_shift(shift)
    have = finished_evaluations(store, scenarios, trials, perception, detector, spec)
    todo: list[tuple[str, Any, WorldConfig]] = []
    for b in baselines:
        todo.append(policy_target(store, baseline=b, calibrate=calibrate))
    for run_id in run_ids:
        target = policy_target(store, run_id=run_id, calibrate=calibrate)
        if target[1].status == "FINISHED":
            todo.append(target)
    if pretrained:
        todo.append(policy_target(store, pretrained=True, calibrate=calibrate))
    todo = [t for t in todo if target_key(t) not in have]
    new: list[int] = []
    for world in dict.fromkeys(w for _, _, w in todo):  # one env per world, in order
        env = make_env(scenarios, perception, detector, world=world, shift=spec.shift)
        try:
            for target in todo:
                name, record, w = target
                if w != world:
                    continue
                new.append(evaluate(_controller(name, record), scenarios, trials, perception,
                                    store, name, run_id=target_key(target)[1],
                                    suite=str(suite), detector=detector, progress=progress,
                                    env=env, shift=spec, workers=workers, purpose=purpose))
        finally:
            env.close()
    return new


def policy_target(store: Store, *, baseline: str | None = None, run_id: int | None = None,
                  pretrained: bool = False, calibrate: str | None = None
                  ) -> tuple[str, Any, WorldConfig]:
    """(the name its evaluations are recorded under, what makes its controller, its world)
    of one policy: a baseline (record None; the default world), a trained run (its
    `RunRecord`; the world it trained in) or, with `pretrained`, the shipped policy (its
    `Pretrained`; the world it trained in) — the world with the camera's self-calibration
    `calibrate` (None: the world's own). An unknown baseline or run fails here, before
    anything runs; no network is loaded."""
    from vgpa_cli.training.methods import BASELINE, method, run_label

    if baseline is not None:
        method(baseline, BASELINE)
        return baseline, None, WorldConfig().with_calibration(calibrate)
    if run_id is not None:
        record = store.get_run(run_id)
        world = WorldConfig.from_dict(record.world_config).with_calibration(calibrate)
        return run_label(record), record, world
    if not pretrained:
        raise ValueError("policy_target needs a baseline, a run id or pretrained")
    from vgpa_cli.training.methods import load_shipped

    shipped = load_shipped()
    return pretrained_name(shipped.method), shipped, shipped.world.with_calibration(calibrate)


def target_key(target: tuple[str, Any, WorldConfig]) -> tuple[str, int | None, WorldConfig]:
    """What one policy's evaluations are found by among `finished_evaluations`."""
    name, record, world = target
    is_run = record is not None and not hasattr(record, "controller")
    return name, record.id if is_run else None, world


def finished_evaluations(store: Store, scenarios: Sequence[Scenario], trials: int,
                         perception: str, detector: str | None = "color",
                         shift: ShiftSpec | Shift | str | Path | None = None
                         ) -> dict[tuple[str, int | None, WorldConfig | None], int]:
    """The finished evaluations of this protocol — the same suite content (`suite_hash`),
    perception, detector (under the camera), trials per scene and domain `shift` (by name
    and distribution) — as (method, run id, world) → the latest evaluation id."""
    spec = resolve_shift(shift)
    digest = suite_hash(scenarios)
    return {(e.method, e.run_id, _world_of(e.world_config)): e.id
            for e in store.list_evaluations()
            if e.finished and e.suite_hash == digest and e.perception == perception
            and e.trials_per_scene == int(trials) and e.shift == spec.name
            and shift_digest(e.shift_params) == spec.digest
            and (perception != "camera" or e.detector == detector)}


def _controller(name: str, record):
    """The controller of a baseline (record None), a run (its record) or the shipped policy
    (its `Pretrained`, which makes its own)."""
    from vgpa_cli.training.methods import method

    if record is None:
        return method(name).controller(None)
    if hasattr(record, "controller"):
        controller = record.controller()
        controller.name = name
        return controller
    return method(record.method).controller(record)


def _world_of(stored: dict[str, Any] | None) -> WorldConfig | None:
    """The world an evaluation ran in (a schema-1 one, None: the default); None for a world
    of fields this code does not know, which then matches nothing."""
    try:
        return WorldConfig.from_dict(stored)
    except VgpaError:
        return None
