"""The store API: the only way the rest of vgpa reads and writes the results database.

Every write is one short transaction (`with session.begin()`), so a killed process loses at
most the row in flight and another process never waits long on a lock. Readers get plain
records (`RunRecord`) or pandas frames, never live ORM objects.

    store = Store()                       # VGPA_DB or sqlite:///runs/vgpa.db
    rid = store.create_run("vgpa-default-s0-20261213T111500", "vgpa", "default", cfg, 0, "runs/x",
                           world_config=world.to_dict())
    store.add_epoch(rid, epoch=1, high_success=0.2, low_success=0.5)
    eid = store.create_evaluation("direct", "scenarios/test", "camera", trials_per_scene=3,
                                  suite_hash=suite_hash(scenarios), suite_split="test")
    store.add_trial(eid, scenario_id="test-dense-000", level="dense", trial=0, success=1, ...)
"""

from __future__ import annotations

import json
from collections.abc import Iterable, Sequence
from typing import Any

import pandas as pd
from sqlalchemy import delete, func, select
from sqlalchemy.exc import IntegrityError

from vgpa_cli.db.engine import resolve_url, sessionmaker_for
from vgpa_cli.db.models import (
    RUN_STATUSES, Epoch, Episode, Evaluation, OptionStep, Run, Trial, utcnow,
)
from vgpa_cli.db.records import (
    EvaluationRecord, RunRecord, _json, _parse, _run_record, code_version, regime_label,
)
from vgpa_cli.errors import NotFoundError, VgpaError
from vgpa_cli.suites import refuse_choice_on_held_out_split

EPOCH_COLUMNS = [c.name for c in Epoch.__table__.columns if c.name not in ("id",)]
TRIAL_COLUMNS = [c.name for c in Trial.__table__.columns if c.name not in ("id",)]
EVAL_COLUMNS = ["method", "run_id", "suite", "suite_hash", "suite_split", "perception",
                "detector", "weights", "shift", "shift_params", "world_config", "calibrate",
                "trials_per_scene", "created_at", "finished", "purpose"]

RUN_BUDGET_COLUMNS = ["run_preset", "run_episodes", "run_seed"]
"""The evaluated run's preset and the episodes its config asked for (`run_budget`): a run
trained at another budget than its preset's is another row of Table I; and its seed (a seed
trained again replaces its earlier run there)."""


def run_budget(config: str | None) -> tuple[str | None, int | None]:
    """(preset, epochs × episodes per epoch) of a run's config JSON, in today's parts
    (`run.epochs`) or a run's of before them (top-level `epochs`); None where unreadable."""
    try:
        data = json.loads(config or "{}")
        part = data.get("run") if isinstance(data.get("run"), dict) else data
        return data.get("preset"), int(part["epochs"]) * int(part["episodes_per_epoch"])
    except (ValueError, KeyError, TypeError, AttributeError):
        return None, None


class Store:
    """The results database at `url` (None → `VGPA_DB` or `sqlite:///runs/vgpa.db`).
    `create=False` for a command that only reads: the database must already be there."""

    def __init__(self, url: str | None = None, create: bool = True) -> None:
        self.url = resolve_url(url)
        self._sessions = sessionmaker_for(self.url, create)  # opens and checks the schema now

    # ------------------------------------------------------------------ runs
    def create_run(self, name: str, method: str, preset: str, config: dict[str, Any],
                   seed: int, run_dir: str, world_config: dict[str, Any] | None = None,
                   settings_from: dict[str, str] | None = None) -> int:
        now = utcnow()
        run = Run(name=name, method=method, preset=preset, status="RUNNING",
                  config=_json(config), seed=int(seed), code_version=code_version(),
                  world_config=_json(world_config), settings_from=_json(settings_from),
                  run_dir=str(run_dir), started_at=now,
                  heartbeat_at=now, epochs_done=0, episodes_done=0, env_steps=0)
        try:
            with self._sessions.begin() as s:
                s.add(run)
                s.flush()
                return int(run.id)
        except IntegrityError:
            raise VgpaError(f"a run named '{name}' already exists") from None

    def get_run(self, run_id: int) -> RunRecord:
        with self._sessions() as s:
            run = s.get(Run, int(run_id))
            if run is None:
                raise NotFoundError(f"unknown run id {run_id}")
            return _run_record(run)

    def find_run(self, name: str) -> RunRecord:
        with self._sessions() as s:
            run = s.execute(select(Run).where(Run.name == name)).scalar_one_or_none()
            if run is None:
                raise NotFoundError(f"unknown run '{name}'")
            return _run_record(run)

    def list_runs(self) -> list[RunRecord]:
        with self._sessions() as s:
            return [_run_record(r) for r in s.execute(select(Run).order_by(Run.id)).scalars()]

    def heartbeat(self, run_id: int, epochs_done: int, episodes_done: int,
                  env_steps: int) -> None:
        with self._sessions.begin() as s:
            run = self._run(s, run_id)
            run.epochs_done, run.episodes_done = int(epochs_done), int(episodes_done)
            run.env_steps, run.heartbeat_at = int(env_steps), utcnow()

    def set_status(self, run_id: int, status: str) -> None:
        if status not in RUN_STATUSES:
            raise VgpaError(f"unknown run status '{status}' ({', '.join(RUN_STATUSES)})")
        with self._sessions.begin() as s:
            run = self._run(s, run_id)
            run.status = status
            run.heartbeat_at = utcnow()
            run.finished_at = None if status == "RUNNING" else utcnow()

    # ------------------------------------------------------------------ training rows
    def add_epoch(self, run_id: int, **columns: Any) -> None:
        """Write one epoch; a resumed run re-writing an epoch replaces the old row."""
        if "epoch" not in columns:
            raise TypeError("add_epoch needs epoch=")
        row = _only(columns, EPOCH_COLUMNS, "epochs")
        if isinstance(row.get("extra"), (dict, list)):
            row["extra"] = json.dumps(row["extra"], sort_keys=True, default=str)
        with self._sessions.begin() as s:
            self._run(s, run_id)
            s.execute(delete(Epoch).where(Epoch.run_id == run_id,
                                          Epoch.epoch == int(row["epoch"])))
            s.add(Epoch(run_id=run_id, **{k: v for k, v in row.items() if k != "run_id"}))

    def add_episodes(self, run_id: int, rows: Sequence[dict[str, Any]]) -> int:
        """Bulk insert; rows whose (run_id, episode) already exist are skipped. Returns the
        number written."""
        return self._add_unique(run_id, rows, Episode, ("episode",))

    def add_options(self, run_id: int, rows: Sequence[dict[str, Any]]) -> int:
        """Bulk insert of high-level steps; existing (run_id, episode, k) are skipped."""
        return self._add_unique(run_id, rows, OptionStep, ("episode", "k"))

    def add_episode(self, run_id: int, episode: dict[str, Any],
                    options: Sequence[dict[str, Any]], epochs_done: int,
                    env_steps: int) -> None:
        """One training episode, its options and the run's heartbeat, in one transaction
        (what a loop writes after every episode: a kill loses at most the one in flight)."""
        with self._sessions.begin() as s:
            self._insert_unique(s, run_id, [episode], Episode, ("episode",))
            self._insert_unique(s, run_id, options, OptionStep, ("episode", "k"))
            run = self._run(s, run_id)
            run.epochs_done, run.episodes_done = int(epochs_done), int(episode["episode"]) + 1
            run.env_steps, run.heartbeat_at = int(env_steps), utcnow()

    def delete_after(self, run_id: int, epoch: int) -> None:
        """Drop epochs, episodes and options beyond `epoch` (resume from its checkpoint)."""
        with self._sessions.begin() as s:
            self._run(s, run_id)
            kept = s.execute(select(func.max(Episode.episode)).where(
                Episode.run_id == run_id, Episode.epoch <= epoch)).scalar()
            last = -1 if kept is None else int(kept)
            s.execute(delete(OptionStep).where(OptionStep.run_id == run_id,
                                               OptionStep.episode > last))
            s.execute(delete(Episode).where(Episode.run_id == run_id, Episode.epoch > epoch))
            s.execute(delete(Epoch).where(Epoch.run_id == run_id, Epoch.epoch > epoch))

    def epochs_frame(self, run_ids: Iterable[int] | None = None) -> pd.DataFrame:
        """Every epoch row with its run's name, method, preset and seed. `method` is the
        run's label (`regime_label`, as `run_label`): a run trained under domain
        randomisation is `vgpa[randomize all]`, so Fig. 2, Fig. 3 and the final-success
        tables never pool it with the method's plain seeds, as Table I does not."""
        stmt = (select(Epoch, Run.name, Run.method, Run.config, Run.preset, Run.seed)
                .join(Run, Run.id == Epoch.run_id).order_by(Epoch.run_id, Epoch.epoch))
        if run_ids is not None:
            stmt = stmt.where(Epoch.run_id.in_([int(r) for r in run_ids]))
        cols = EPOCH_COLUMNS + ["name", "method", "preset", "seed"]
        with self._sessions() as s:
            data = [{**{c: getattr(e, c) for c in EPOCH_COLUMNS}, "name": n,
                     "method": regime_label(m, json.loads(cfg or "{}")), "preset": p,
                     "seed": sd}
                    for e, n, m, cfg, p, sd in s.execute(stmt)]
        return pd.DataFrame(data, columns=cols)

    def last_epochs(self) -> dict[int, tuple[int, float, float]]:
        """Per run with epochs: (epoch, high_success, low_success) of its last epoch — the
        validation success it stands at (`vgpa runs list`)."""
        last = (select(Epoch.run_id, func.max(Epoch.epoch).label("epoch"))
                .group_by(Epoch.run_id).subquery())
        stmt = select(Epoch.run_id, Epoch.epoch, Epoch.high_success, Epoch.low_success).join(
            last, (last.c.run_id == Epoch.run_id) & (last.c.epoch == Epoch.epoch))
        with self._sessions() as s:
            return {int(r): (int(e), float(h), float(lo)) for r, e, h, lo in s.execute(stmt)}

    def episodes_frame(self, run_id: int) -> pd.DataFrame:
        cols = [c.name for c in Episode.__table__.columns if c.name != "id"]
        with self._sessions() as s:
            rows = s.execute(select(Episode).where(Episode.run_id == run_id)
                             .order_by(Episode.episode)).scalars()
            data = [{c: getattr(r, c) for c in cols} for r in rows]
        return pd.DataFrame(data, columns=cols)

    # ------------------------------------------------------------------ evaluations
    def create_evaluation(self, method: str, suite: str, perception: str,
                          trials_per_scene: int, run_id: int | None = None,
                          detector: str | None = None, *, suite_hash: str | None = None,
                          suite_split: str | None = None, weights: str | None = None,
                          shift: str = "", shift_params: dict[str, Any] | None = None,
                          world_config: dict[str, Any] | None = None,
                          calibrate: str = "none", purpose: str | None = None) -> int:
        """One evaluation (unfinished until `finish_evaluation`). What Table I keys its rows
        by: `suite_hash` (the suite's content), perception, detector and `weights` (their
        content hash), `shift` ('' for none), the world it ran in and the camera's
        `calibrate`; `purpose`, what it was made to choose (None: a report). An evaluation
        made to choose is refused on a suite labelled held-out (the record's last gate;
        content is checked before any trial runs: `suites.refuse_choice_on_held_out`)."""
        if perception not in ("state", "camera"):
            raise VgpaError(f"unknown perception '{perception}' (state or camera)")
        refuse_choice_on_held_out_split(suite_split, purpose, f"{method} on {suite}")
        with self._sessions.begin() as s:
            if run_id is not None:
                self._run(s, run_id)
            ev = Evaluation(method=method, run_id=run_id, suite=str(suite),
                            suite_hash=suite_hash, suite_split=suite_split,
                            perception=perception, detector=detector, weights=weights,
                            shift=str(shift or ""), shift_params=_json(shift_params),
                            world_config=_json(world_config), calibrate=str(calibrate),
                            trials_per_scene=int(trials_per_scene), created_at=utcnow(),
                            finished=False, purpose=purpose or None)
            s.add(ev)
            s.flush()
            return int(ev.id)

    def add_trial(self, evaluation_id: int, **columns: Any) -> None:
        """One trial, in its own transaction: a killed eval keeps every trial it wrote."""
        row = _only(columns, TRIAL_COLUMNS, "trials")
        with self._sessions.begin() as s:
            if s.get(Evaluation, int(evaluation_id)) is None:
                raise NotFoundError(f"unknown evaluation id {evaluation_id}")
            row.pop("evaluation_id", None)
            for key in ("shift_sample", "calibration"):
                if isinstance(row.get(key), dict):
                    row[key] = _json(row[key])
            s.add(Trial(evaluation_id=int(evaluation_id), **row))

    def finish_evaluation(self, evaluation_id: int) -> None:
        with self._sessions.begin() as s:
            ev = s.get(Evaluation, int(evaluation_id))
            if ev is None:
                raise NotFoundError(f"unknown evaluation id {evaluation_id}")
            ev.finished = True

    def get_evaluation(self, evaluation_id: int) -> EvaluationRecord:
        found = [e for e in self.list_evaluations() if e.id == int(evaluation_id)]
        if not found:
            raise NotFoundError(f"unknown evaluation id {evaluation_id}")
        return found[0]

    def list_evaluations(self, run_id: int | None = None) -> list[EvaluationRecord]:
        n = (select(Trial.evaluation_id, func.count(Trial.id).label("n"))
             .group_by(Trial.evaluation_id).subquery())
        stmt = (select(Evaluation, func.coalesce(n.c.n, 0))
                .outerjoin(n, n.c.evaluation_id == Evaluation.id).order_by(Evaluation.id))
        if run_id is not None:
            stmt = stmt.where(Evaluation.run_id == run_id)
        with self._sessions() as s:
            return [EvaluationRecord(id=e.id, method=e.method, run_id=e.run_id, suite=e.suite,
                                     suite_hash=e.suite_hash, suite_split=e.suite_split,
                                     perception=e.perception, detector=e.detector,
                                     weights=e.weights, shift=e.shift or "",
                                     shift_params=_parse(e.shift_params),
                                     world_config=_parse(e.world_config),
                                     calibrate=e.calibrate or "none",
                                     trials_per_scene=e.trials_per_scene,
                                     created_at=e.created_at, finished=bool(e.finished),
                                     n_trials=int(k), purpose=e.purpose)
                    for e, k in s.execute(stmt)]

    def trials_frame(self, evaluation_ids: Iterable[int] | None = None,
                     finished_only: bool = False) -> pd.DataFrame:
        """Trials joined with their evaluation's method, run, suite, perception, detector."""
        stmt = (select(Trial, Evaluation).join(Evaluation, Evaluation.id == Trial.evaluation_id)
                .order_by(Trial.evaluation_id, Trial.scenario_id, Trial.trial))
        if evaluation_ids is not None:
            stmt = stmt.where(Trial.evaluation_id.in_([int(e) for e in evaluation_ids]))
        if finished_only:
            stmt = stmt.where(Evaluation.finished.is_(True))
        cols = TRIAL_COLUMNS + EVAL_COLUMNS + RUN_BUDGET_COLUMNS
        with self._sessions() as s:
            budgets = {r.id: (*run_budget(r.config), r.seed)
                       for r in s.execute(select(Run)).scalars()}
            data = [{**{c: getattr(t, c) for c in TRIAL_COLUMNS},
                     **{c: getattr(e, c) for c in EVAL_COLUMNS},
                     **dict(zip(RUN_BUDGET_COLUMNS, budgets.get(e.run_id, (None,) * 3)))}
                    for t, e in s.execute(stmt)]
        return pd.DataFrame(data, columns=cols)

    # ------------------------------------------------------------------ copying
    def copy_from(self, source: Store, run_ids: Iterable[int] = (),
                  evaluation_ids: Iterable[int] = ()) -> dict[str, Any]:
        """Copy finished runs (their row and epochs, and every finished evaluation of theirs
        with its trials) and finished evaluations (with their trials, and their run) from
        `source` into this database — what `results/` keeps: no episodes, no options, no
        checkpoints. Ids are this database's own; a run already here (by name) and an
        evaluation already here (the same method, run, suite, perception, detector, weights,
        shift, world, trials per scene and creation time) are kept, not doubled. Returns the
        counts `runs`, `evaluations` (copied) and `runs_kept`, `evaluations_kept`, and
        `evaluation_ids`: each source evaluation's id here (copied or kept)."""
        with source._sessions() as s:
            runs = {int(r): self._copyable(s, Run, r, "run") for r in run_ids}
            evals = {int(e): self._copyable(s, Evaluation, e, "evaluation")
                     for e in evaluation_ids}
            if runs:
                for ev in s.execute(select(Evaluation).where(
                        Evaluation.run_id.in_(list(runs)),
                        Evaluation.finished.is_(True))).scalars():
                    evals.setdefault(ev.id, ev)
            for ev in list(evals.values()):
                if ev.run_id is not None and ev.run_id not in runs:
                    runs[ev.run_id] = self._copyable(s, Run, ev.run_id, "run")
            epochs = {r: [_columns(e, ("id", "run_id")) for e in s.execute(
                select(Epoch).where(Epoch.run_id == r).order_by(Epoch.epoch)).scalars()]
                for r in runs}
            trials = {e: [_columns(t, ("id", "evaluation_id")) for t in s.execute(
                select(Trial).where(Trial.evaluation_id == e)).scalars()] for e in evals}
            run_rows = {r: _columns(run, ("id",)) for r, run in runs.items()}
            eval_rows = {e: _columns(ev, ("id",)) for e, ev in evals.items()}
        counts: dict[str, Any] = dict.fromkeys(
            ("runs", "runs_kept", "evaluations", "evaluations_kept"), 0)
        ids: dict[int, int] = {}
        counts["evaluation_ids"] = ids
        with self._sessions.begin() as d:
            new_id: dict[int, int] = {}
            for old, row in run_rows.items():
                here = d.execute(select(Run.id).where(Run.name == row["name"])).scalar()
                if here is None:
                    here = d.execute(Run.__table__.insert().values(**row)).inserted_primary_key[0]
                    if epochs[old]:
                        d.execute(Epoch.__table__.insert(),
                                  [{**e, "run_id": here} for e in epochs[old]])
                    counts["runs"] += 1
                else:
                    counts["runs_kept"] += 1
                new_id[old] = int(here)
            have = {_evaluation_key(_columns(ev, ("id",))): ev.id
                    for ev in d.execute(select(Evaluation)).scalars()}
            for old, row in eval_rows.items():
                row = {**row, "run_id": new_id.get(row["run_id"])}
                if _evaluation_key(row) in have:
                    counts["evaluations_kept"] += 1
                    ids[old] = int(have[_evaluation_key(row)])
                    continue
                here = d.execute(Evaluation.__table__.insert().values(**row)
                                 ).inserted_primary_key[0]
                ids[old] = int(here)
                if trials[old]:
                    d.execute(Trial.__table__.insert(),
                              [{**t, "evaluation_id": here} for t in trials[old]])
                counts["evaluations"] += 1
        return counts

    @staticmethod
    def _copyable(s, model, key: int, what: str):
        row = s.get(model, int(key))
        if row is None:
            raise NotFoundError(f"unknown {what} id {key}")
        done = row.status == "FINISHED" if model is Run else bool(row.finished)
        if not done:
            raise VgpaError(f"{what} {key} is not finished: only finished {what}s are kept "
                            "in the record")
        return row

    # ------------------------------------------------------------------ internals
    @staticmethod
    def _run(s, run_id: int) -> Run:
        run = s.get(Run, int(run_id))
        if run is None:
            raise NotFoundError(f"unknown run id {run_id}")
        return run

    def _add_unique(self, run_id: int, rows: Sequence[dict[str, Any]], model,
                    key: tuple[str, ...]) -> int:
        if not rows:
            return 0
        with self._sessions.begin() as s:
            self._run(s, run_id)
            return self._insert_unique(s, run_id, rows, model, key)

    def _insert_unique(self, s, run_id: int, rows: Sequence[dict[str, Any]], model,
                       key: tuple[str, ...]) -> int:
        if not rows:
            return 0
        allowed = [c.name for c in model.__table__.columns if c.name not in ("id", "run_id")]
        clean = [_only(r, allowed, model.__tablename__) for r in rows]
        episodes = sorted({int(r["episode"]) for r in clean})
        have = {tuple(row) for row in s.execute(
            select(*[getattr(model, k) for k in key]).where(
                model.run_id == run_id, model.episode.in_(episodes)))}
        fresh, seen = [], set()
        for r in clean:
            k = tuple(int(r[c]) for c in key)
            if k in have or k in seen:
                continue
            seen.add(k)
            fresh.append({**r, "run_id": run_id})
        if fresh:
            s.execute(model.__table__.insert(), fresh)
        return len(fresh)


def _only(columns: dict[str, Any], allowed: list[str], table: str) -> dict[str, Any]:
    unknown = sorted(set(columns) - set(allowed))
    if unknown:
        raise TypeError(f"{table} has no column(s) {', '.join(unknown)}")
    return dict(columns)


def _columns(row: Any, leave: tuple[str, ...]) -> dict[str, Any]:
    """A mapped row's column values (but `leave`), as an insert takes them."""
    return {c.name: getattr(row, c.name) for c in row.__table__.columns if c.name not in leave}


def _evaluation_key(row: dict[str, Any]) -> tuple:
    """What makes two evaluation rows one (`copy_from`): all but the id and `finished`."""
    when = row["created_at"]
    return (*(row[k] for k in EVAL_COLUMNS if k not in ("created_at", "finished")),
            when.replace(tzinfo=None).isoformat() if when is not None else None)
