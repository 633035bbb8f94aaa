"""The grasp's initiation set, measured: where may a push hand over? (docs/design.md §5, issue 20)

Hand-over states are sampled from the scripted push family (`PushPlan`s with varied
overshoot, rim height, axis and speed) on training scenes: the plan's own hand-over (where it
labels the swallow), cuts at random steps of its push, and cuts followed by a few random
actions. From each state every grasp given (the tuned scripted swallow, and optionally a
learnt π_grasp) runs to the trial's end in a branch of the same world (`save_world` /
`restore_world`), and whether it harvested is recorded with the state's perceivable features
(`handover_features`: read from the push's observation vector only). `fit_chain_test` then
searches the box of `envs.chaining` (offset, along, across, and the radius inside which
another obstacle is in the way) for the one that passes most of the tuned push's own
hand-overs while ≥ 95 % of the sampled states it passes harvest with the scripted swallow.

Only training scenes are sampled (`check_training_suite`): the test is fitted, never tuned on
the held-out suite.
"""

from __future__ import annotations

import dataclasses
import itertools
import math
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np

from vgpa_cli.teachers.scripted import TUNED_PUSH_PLAN, PlanController, PushPlan
from vgpa_cli.config import TaskConfig
from vgpa_cli.envs import rewards as R
from vgpa_cli.envs.chaining import push_frame
from vgpa_cli.policy.observation import MAX_OBSTACLES, OBS_LAYOUT
from vgpa_cli.evaluation.protocol import trial_seed
from vgpa_cli.scenarios.model import Scenario

FEATURES = ("offset", "along", "across", "cup_z", "obstacle_z", "others_min", "displacement")
"""What `handover_features` reads off the observation: the handled obstacle's horizontal
distance from the target's axis, the cup's (along, across) in the push's frame, the cup's and
the obstacle's heights relative to the target, the horizontal distance of the nearest other
obstacle in the ROI's height band (1 m if none), the target's displacement (all in m)."""


def plan_family_for_sampling() -> list[PushPlan]:
    """The tuned push first, then its neighbours: overshoot, rim height, axis, push speed."""
    plans = [TUNED_PUSH_PLAN]
    for overshoot, rim, axis, speed in itertools.product(
            (-0.004, 0.004, 0.012, 0.020), (0.0, 0.5), ("x", "y"), (0.4, 0.8)):
        p = dataclasses.replace(TUNED_PUSH_PLAN, overshoot=overshoot, rim=rim, axis=axis,
                                push_speed=speed)
        if p not in plans:
            plans.append(p)
    return plans


def handover_features(observation: np.ndarray, task: TaskConfig) -> dict[str, float] | None:
    """The perceivable features of a push's state (None when no obstacle is handled)."""
    o = np.asarray(observation, dtype=float)
    if o[OBS_LAYOUT["handled_present"]][0] < 0.5:
        return None
    h = o[OBS_LAYOUT["handled_minus_target"]]
    c = o[OBS_LAYOUT["ee_minus_target"]]
    offset, along, across = push_frame(h, c)
    base = OBS_LAYOUT["obstacles_minus_target"].start
    others = []
    for k in range(MAX_OBSTACLES):
        q = o[base + 4 * k: base + 4 * k + 3]
        if o[base + 4 * k + 3] > 0.5 and float(np.linalg.norm(q - h)) > 1e-4 and \
                -task.roi_below <= q[2] <= task.roi_above:
            others.append(math.hypot(q[0], q[1]))
    return {"offset": offset, "along": along, "across": across, "cup_z": float(c[2]),
            "obstacle_z": float(h[2]), "others_min": min(others) if others else 1.0,
            "displacement": float(np.linalg.norm(o[OBS_LAYOUT["target_displacement"]]))}


Grasp = Callable[[], Any]
"""A factory of a grasp controller (`begin_trial` / `act`) run from a hand-over state."""


@dataclass
class Sampler:
    env: Any
    """A harvest env (ground-truth or noisy observer) holding the training scenes."""
    grasps: dict[str, Grasp]
    rng: np.random.Generator
    cut_prob: float = 0.12
    """Chance of a cut at each push step whose obstacle is ≥ 30 mm off the axis (a quarter of
    it nearer): the states near a hand-over are the ones that decide the box."""
    perturb_prob: float = 0.3
    """Chance that a cut is followed by 1–3 random actions before its grasp."""

    def __post_init__(self) -> None:
        clash = set(self.grasps) & {*FEATURES, "plan", "scene", "level", "trial", "kind"}
        if clash:
            raise ValueError(f"grasp names {sorted(clash)} would overwrite a row's fields")

    def trial(self, scenario: Scenario, k: int, plan: PushPlan, plan_index: int
              ) -> list[dict[str, Any]]:
        env = self.env
        obs, _ = env.reset(seed=trial_seed(scenario, k), options={"scenario": scenario})
        ctrl = PlanController(plan)
        ctrl.begin_trial(env)
        rows: list[dict[str, Any]] = []
        pushing = False
        last_push_obs = None
        meta = {"plan": plan_index, "scene": scenario.id, "level": scenario.level, "trial": k}
        while True:
            a = ctrl.act(env, obs)
            if env.option == R.PUSH:
                pushing = True
                last_push_obs = env._obs()["observation"]  # noqa: SLF001
                f = handover_features(last_push_obs, env.cfg.task)
                if f is not None:
                    p = self.cut_prob if f["offset"] >= 0.030 else 0.25 * self.cut_prob
                    if self.rng.random() < p:
                        n = int(self.rng.integers(1, 4)) if self.rng.random() < \
                            self.perturb_prob else 0
                        rows += self.branch(n, {**meta, "kind": "perturbed" if n else "cut"})
            elif pushing:  # the plan's own hand-over: the step it labels the swallow
                pushing = False
                f = handover_features(last_push_obs, env.cfg.task)
                if f is not None:
                    rows += self.branch(0, {**meta, "kind": "handover"}, features=f)
            obs, _, term, trunc, _ = env.step(a)
            if term or trunc:
                return rows

    def branch(self, random_steps: int, meta: dict[str, Any],
               features: dict[str, float] | None = None) -> list[dict[str, Any]]:
        """From the world as it is: `random_steps` random actions (still the push), the
        features, then each grasp to the trial's end; the world is put back after each."""
        env = self.env
        snap = env.save_world()
        try:
            for _ in range(random_steps):
                _, _, term, trunc, _ = env.step(self.rng.uniform(-0.5, 0.5, 5).astype(np.float32))
                if term or trunc:
                    return []
            if features is None:
                features = handover_features(env._obs()["observation"], env.cfg.task)  # noqa: SLF001
                if features is None:
                    return []
            inner = env.save_world()
            outcome = {}
            for name, make in self.grasps.items():
                env.restore_world(inner)
                outcome[name] = run_grasp(env, make())
            return [{**meta, **features, **outcome}]
        finally:
            env.restore_world(snap)


def run_grasp(env, controller) -> bool:
    """Run `controller` as the grasp from the env's current state to the trial's end."""
    env.set_option(R.GRASP)
    controller.begin_trial(env)
    obs = env._obs()  # noqa: SLF001
    while True:
        obs, _, term, trunc, info = env.step(controller.act(env, obs))
        if term or trunc:
            return bool(info["harvest_success"])


def sample_handovers(scenarios: Sequence[Scenario], sampler: Sampler,
                     plans: Sequence[PushPlan], trials_first: int = 3, trials_rest: int = 1,
                     on_plan: Callable[[int, int], None] | None = None) -> list[dict[str, Any]]:
    """Every plan on every scene (the first plan, the tuned push, over `trials_first` trial
    starts, the others over `trials_rest`)."""
    rows: list[dict[str, Any]] = []
    for i, plan in enumerate(plans):
        for s in scenarios:
            for k in range(trials_first if i == 0 else trials_rest):
                rows += sampler.trial(s, k, plan, i)
        if on_plan is not None:
            on_plan(i, len(rows))
    return rows


# ---------------------------------------------------------------------------- the fit
@dataclass(frozen=True)
class ChainBox:
    offset: tuple[float, float]
    along: tuple[float, float]
    across: float
    clear: float

    def passes(self, rows: Sequence[dict[str, Any]], stay_put: float) -> np.ndarray:
        f = {k: np.array([r[k] for r in rows]) for k in FEATURES}
        return ((f["offset"] >= self.offset[0]) & (f["offset"] <= self.offset[1])
                & (f["along"] >= self.along[0]) & (f["along"] <= self.along[1])
                & (np.abs(f["across"]) <= self.across) & (f["others_min"] >= self.clear)
                & (f["displacement"] <= stay_put))

    def as_task(self) -> dict[str, Any]:
        """The `[world.task]` fields of this box."""
        return {"chain_offset": list(self.offset), "chain_along": list(self.along),
                "chain_across": self.across, "chain_clear": self.clear}


@dataclass(frozen=True)
class BoxScore:
    box: ChainBox
    precision: float
    """Share of the sampled states the box passes that the scripted swallow harvests from."""
    recall: float
    """Share of the tuned push's own hand-overs the box passes."""
    passed: int
    handovers: int

    def to_dict(self) -> dict[str, Any]:
        return {**self.box.as_task(), "precision": self.precision, "recall": self.recall,
                "passed": self.passed, "handovers": self.handovers}


def score_box(box: ChainBox, rows: Sequence[dict[str, Any]], stay_put: float,
              grasp: str = "scripted") -> BoxScore:
    ok = np.array([bool(r[grasp]) for r in rows])
    tuned = np.array([r["kind"] == "handover" and r["plan"] == 0 for r in rows])
    m = box.passes(rows, stay_put)
    return BoxScore(box, float(ok[m].mean()) if m.any() else 0.0,
                    float(m[tuned].mean()) if tuned.any() else 0.0, int(m.sum()),
                    int(tuned.sum()))


def fit_chain_test(rows: Sequence[dict[str, Any]], stay_put: float, precision: float = 0.95,
                   min_passed: int = 50) -> list[BoxScore]:
    """Every box of the grid, ranked: those reaching `precision` first, then by recall of
    the tuned push's hand-overs, then by precision."""
    grid = itertools.product(
        [(lo, hi) for lo in (0.030, 0.032, 0.034, 0.036, 0.038, 0.040, 0.042, 0.044)
         for hi in (0.060, 0.066)],
        [(lo, hi) for lo in (-0.012, -0.008, -0.004, 0.0, 0.004, 0.008)
         for hi in (0.014, 0.016, 0.020)],
        (0.004, 0.006, 0.008, 0.010, 0.013, 0.016),
        (0.020, 0.022, 0.024, 0.026))
    scores = [score_box(ChainBox(off, al, ac, cl), rows, stay_put)
              for off, al, ac, cl in grid]
    scores = [s for s in scores if s.passed >= min_passed]
    scores.sort(key=lambda s: (s.precision >= precision, s.recall, s.precision), reverse=True)
    return scores
