"""The results database: the store API contract, resume semantics, URLs and schema versions."""

from __future__ import annotations

import sqlite3
from pathlib import Path

import pytest

from vgpa_cli.db import DatabaseError, SCHEMA_VERSION, Store
from vgpa_cli.errors import NotFoundError, VgpaError


@pytest.fixture()
def store(tmp_path):
    return Store(f"sqlite:///{tmp_path / 'vgpa.db'}")


def _run(store, name="vgpa-smoke-s0-1"):
    return store.create_run(name, "vgpa", "smoke", {"lr": 1e-3, "net": [64, 64]}, 0, "runs/x")


def test_run_lifecycle(store):
    rid = _run(store)
    rec = store.get_run(rid)
    assert (rec.name, rec.method, rec.preset, rec.status, rec.seed) == (
        "vgpa-smoke-s0-1", "vgpa", "smoke", "RUNNING", 0)
    assert rec.config == {"lr": 1e-3, "net": [64, 64]}
    assert rec.code_version.startswith("0.1.0")
    store.heartbeat(rid, epochs_done=2, episodes_done=20, env_steps=4000)
    store.set_status(rid, "FINISHED")
    rec = store.get_run(rid)
    assert (rec.epochs_done, rec.episodes_done, rec.env_steps) == (2, 20, 4000)
    assert rec.status == "FINISHED" and rec.finished_at is not None
    assert [r.id for r in store.list_runs()] == [rid]
    with pytest.raises(VgpaError, match="unknown run status"):
        store.set_status(rid, "DONE")
    with pytest.raises(VgpaError, match="already exists"):
        _run(store)


def test_unknown_run_id_is_not_found(store):
    with pytest.raises(NotFoundError, match="unknown run id 42"):
        store.get_run(42)


def test_add_epoch_replaces_a_rewritten_epoch(store):
    rid = _run(store)
    store.add_epoch(rid, epoch=1, high_success=0.1, low_success=0.2, vg_episodes=8)
    store.add_epoch(rid, epoch=2, high_success=0.3, low_success=0.4, extra={"loss": 1.5})
    store.add_epoch(rid, epoch=2, high_success=0.35, low_success=0.45)  # resumed: replaces
    df = store.epochs_frame()
    assert df["epoch"].tolist() == [1, 2]
    assert df["high_success"].tolist() == [0.1, 0.35]
    assert df["method"].tolist() == ["vgpa", "vgpa"]
    assert df["alpha_push"].isna().all()  # nullable for methods without PAES
    with pytest.raises(TypeError, match="no column"):
        store.add_epoch(rid, epoch=3, high_success=0, low_success=0, bogus=1)


def test_a_randomised_run_is_its_own_row_in_the_training_comparison(store):
    """Fig. 2/3 and the final-success tables group epochs by `method`: a run trained under
    domain randomisation must not be pooled with the method's plain seeds there either."""
    plain = _run(store)
    rand = store.create_run("vgpa-r", "vgpa", "smoke", {"randomize": "all"}, 0, "runs/y")
    for rid in (plain, rand):
        store.add_epoch(rid, epoch=1, high_success=0.5, low_success=0.5)
    df = store.epochs_frame().set_index("run_id")
    assert df.loc[plain, "method"] == "vgpa"
    assert df.loc[rand, "method"] == "vgpa[randomize all]"


def test_episodes_skip_existing_and_delete_after_drops_the_tail(store):
    rid = _run(store)

    def ep(i, epoch):
        return dict(epoch=epoch, episode=i, scenario_id=f"s{i}", level="dense",
                    vision_guided=i % 2 == 0, success=i % 2, failure_reason=None, steps=50,
                    n_options=2)

    assert store.add_episodes(rid, [ep(0, 1), ep(1, 1), ep(2, 2), ep(3, 2)]) == 4
    assert store.add_episodes(rid, [ep(3, 2), ep(4, 3)]) == 1  # 3 exists: skipped
    store.add_options(rid, [dict(episode=e, k=k, option=k, source="policy", steps=10,
                                 achieved=1) for e in range(5) for k in range(2)])
    for e in (1, 2, 3):
        store.add_epoch(rid, epoch=e, high_success=0.5, low_success=0.5)
    store.delete_after(rid, 1)  # resume from the epoch-1 checkpoint
    assert store.episodes_frame(rid)["episode"].tolist() == [0, 1]
    assert store.epochs_frame([rid])["epoch"].tolist() == [1]
    # the re-run epoch 2 writes its episodes again, with no clash
    assert store.add_episodes(rid, [ep(2, 2)]) == 1
    assert store.add_options(rid, [dict(episode=2, k=0, option=0, source="vision", steps=3,
                                        achieved=0)]) == 1


def test_trials_frame_joins_the_evaluation(store):
    eid = store.create_evaluation("direct", "scenarios/test", "camera", trials_per_scene=3,
                                  detector="color")
    store.add_trial(eid, scenario_id="a", level="slight", trial=0, success=1,
                    failure_reason=None, harvest_time_s=2.5, sim_time_s=2.0,
                    compute_time_s=0.5, steps=48)
    df = store.trials_frame()
    assert df.loc[0, "method"] == "direct" and df.loc[0, "perception"] == "camera"
    assert bool(df.loc[0, "finished"]) is False
    store.finish_evaluation(eid)
    assert store.get_evaluation(eid).finished and store.get_evaluation(eid).n_trials == 1
    with pytest.raises(NotFoundError):
        store.add_trial(99, scenario_id="a", level="slight", trial=0, success=1,
                        harvest_time_s=1, sim_time_s=1, compute_time_s=0, steps=1)
    with pytest.raises(NotFoundError, match="unknown run id 7"):
        store.create_evaluation("vgpa", "s", "state", 3, run_id=7)


def test_sqlite_pragmas_are_on(store):
    from sqlalchemy import text

    from vgpa_cli.db.engine import get_engine

    with get_engine(store.url).connect() as c:
        assert c.execute(text("PRAGMA foreign_keys")).scalar() == 1
        assert c.execute(text("PRAGMA journal_mode")).scalar() == "wal"
        assert c.execute(text("PRAGMA busy_timeout")).scalar() == 30000


def test_other_schema_version_is_refused(tmp_path):
    path = tmp_path / "old.db"
    Store(f"sqlite:///{path}")
    con = sqlite3.connect(path)
    con.execute("UPDATE meta SET value = '99' WHERE key = 'schema_version'")
    con.commit()
    con.close()
    with pytest.raises(DatabaseError, match=f"schema version 99; this vgpa uses version "
                                            f"{SCHEMA_VERSION} and cannot migrate it"):
        Store(f"sqlite:///{path}")


V1_DUMP = Path(__file__).parent / "data" / "schema_v1.sql"


def v1_database(path):
    """A file holding what vgpa wrote before issue 14 (schema version 1)."""
    con = sqlite3.connect(path)
    con.executescript(V1_DUMP.read_text())
    con.close()
    return f"sqlite:///{path}"


def test_a_schema_1_database_is_migrated_and_keeps_its_rows(tmp_path):
    url = v1_database(tmp_path / "v1.db")
    store = Store(url)
    con = sqlite3.connect(tmp_path / "v1.db")
    assert con.execute("SELECT value FROM meta WHERE key = 'schema_version'").fetchone() == (
        str(SCHEMA_VERSION),)
    columns = {t: {r[1] for r in con.execute(f"PRAGMA table_info({t})")}
               for t in ("runs", "evaluations", "trials")}
    con.close()
    assert {"world_config"} <= columns["runs"]
    assert {"suite_hash", "suite_split", "weights", "shift", "shift_params",
            "world_config"} <= columns["evaluations"]
    assert "search_time_s" in columns["trials"]
    (run,) = store.list_runs()
    assert (run.method, run.status, run.world_config) == ("vgpa", "FINISHED", None)
    assert store.epochs_frame([run.id])["high_success"].tolist() == [0.25]
    evs = store.list_evaluations()
    assert [(e.method, e.suite_hash, e.shift) for e in evs] == [("direct", None, ""),
                                                                 ("vgpa", None, "")]
    assert len(store.trials_frame()) == 4 and store.trials_frame()["search_time_s"].isna().all()
    # the migrated database takes schema-2 rows beside the old ones, and opens again
    eid = store.create_evaluation("direct", "scenarios/test", "state", 1, suite_hash="ab" * 32,
                                  suite_split="test", shift="")
    store.add_trial(eid, scenario_id="a", level="slight", trial=0, success=1, harvest_time_s=1,
                    sim_time_s=1, compute_time_s=0, steps=1, search_time_s=0.25)
    assert Store(url).get_evaluation(eid).suite_hash == "ab" * 32


def test_report_on_a_migrated_database_keeps_old_suites_apart(tmp_path):
    """Schema-1 evaluations recorded no content: their suite is known by its folder only and
    stands under its own heading, never pooled with a hashed evaluation of that folder."""
    import pandas as pd
    from typer.testing import CliRunner

    from vgpa_cli.cli.app import app

    url = v1_database(tmp_path / "v1.db")
    store = Store(url)
    eid = store.create_evaluation("direct", "scenarios/test", "state", 1, suite_hash="cd" * 32,
                                  suite_split="test")
    store.add_trial(eid, scenario_id="a", level="slight", trial=0, success=0,
                    failure_reason="timeout", harvest_time_s=8, sim_time_s=8,
                    compute_time_s=0, steps=200)
    store.finish_evaluation(eid)
    r = CliRunner().invoke(app, ["report", "--db", url, "--out", str(tmp_path / "rep")])
    assert r.exit_code == 0, r.output
    t = pd.read_csv(tmp_path / "rep" / "table1.csv", keep_default_na=False)
    direct = t[(t.method == "direct") & (t.level == "all")]
    assert sorted(direct.suite) == ["cdcdcdcdcdcd", "unhashed"]
    assert direct.set_index("suite").loc["unhashed", "trials"] == 3  # the v1 evaluation alone
    assert direct.set_index("suite").loc["cdcdcdcdcdcd", "trials"] == 1
    md = (tmp_path / "rep" / "table1.md").read_text()
    assert md.index("content cdcdcdcdcdcd") < md.index("content not recorded")


def test_bad_urls_are_one_line_errors(tmp_path):
    with pytest.raises(DatabaseError, match="bad database URL"):
        Store("not a url")
    with pytest.raises(DatabaseError, match="cannot use database URL"):
        Store("nosuchdialect://x/y")


def test_env_var_chooses_the_database(tmp_path, monkeypatch):
    url = f"sqlite:///{tmp_path / 'env.db'}"
    monkeypatch.setenv("VGPA_DB", url)
    assert Store().url == url


def _open_new(url, q):
    try:
        from vgpa_cli.db.store import Store
        Store(url)
        q.put("ok")
    except Exception as e:  # noqa: BLE001 - the test reports it
        q.put(repr(e))


def test_workers_opening_a_new_database_at_once_all_succeed(tmp_path):
    """A sweep's first runs create the database together: the losers of the creation race
    must find the winner's schema, not fail with 'table meta already exists'."""
    import multiprocessing as mp

    ctx = mp.get_context("spawn")
    outcomes = []
    for k in range(4):
        url = f"sqlite:///{tmp_path / f'new{k}.db'}"
        q = ctx.Queue()
        procs = [ctx.Process(target=_open_new, args=(url, q)) for _ in range(3)]
        for p in procs:
            p.start()
        for p in procs:
            p.join(60)
        outcomes += [q.get(timeout=10) for _ in procs]
    assert outcomes == ["ok"] * 12
