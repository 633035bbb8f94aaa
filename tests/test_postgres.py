"""PostgreSQL for real: a throwaway server (`pg_server.py`), and against it `vgpa eval` and
`vgpa report`, a smoke run killed with SIGKILL mid-run and resumed, two writers at once, and a
schema-1 database migrated in place.

`make test` installs the `postgres` extra (psycopg 3). These tests skip only where no
PostgreSQL server binaries exist; without the driver they fail, naming the extra.
"""

from __future__ import annotations

import json
import shutil
import signal
import subprocess
import sys
import time
from pathlib import Path

import pandas as pd
import pytest
from typer.testing import CliRunner

from pg_server import server_binaries, start_server  # tests/ is on sys.path under pytest
from vgpa_cli.cli.app import app
from vgpa_cli.db import SCHEMA_VERSION, Store

ROOT = Path(__file__).resolve().parents[1]

pytestmark = pytest.mark.skipif(
    server_binaries() is None,
    reason="no PostgreSQL server binaries (initdb, pg_ctl) on PATH or in "
           "/usr/lib/postgresql/*/bin")


@pytest.fixture(scope="module")
def pg():
    try:
        import psycopg  # noqa: F401
    except ImportError:
        pytest.fail("the PostgreSQL tests need the driver: pip install -e '.[postgres]'")
    server = start_server()
    try:
        yield server
    finally:
        server.stop()


@pytest.fixture()
def suite3(tmp_path):
    d = tmp_path / "s3"
    d.mkdir()
    for sid in ("test-slight-000", "test-moderate-000", "test-dense-000"):
        shutil.copy(ROOT / "scenarios" / "test" / f"{sid}.json", d)
    return d


def _cli(*args: str) -> list[str]:
    return [sys.executable, "-m", "vgpa_cli.cli.app", *args]


def test_eval_and_report_on_postgresql(pg, suite3, tmp_path):
    url = pg.new_database()
    for baseline in ("direct", "scripted-push"):
        r = CliRunner().invoke(app, ["eval", "--baseline", baseline, "--suite", str(suite3),
                                     "--trials", "2", "--db", url])
        assert r.exit_code == 0, r.output
    store = Store(url)
    assert store.url.startswith("postgresql://")
    evs = store.list_evaluations()
    assert [(e.method, e.finished, e.n_trials, e.suite_split) for e in evs] == [
        ("direct", True, 6, "test"), ("scripted-push", True, 6, "test")]
    r = CliRunner().invoke(app, ["report", "--db", url, "--out", str(tmp_path / "rep")])
    assert r.exit_code == 0, r.output
    t = pd.read_csv(tmp_path / "rep" / "table1.csv")
    rows = t[t.level == "all"].set_index("method")
    assert rows["trials"].tolist() == [6, 6]
    trials = store.trials_frame()
    for m in ("direct", "scripted-push"):
        assert rows.loc[m, "successes"] == trials[trials.method == m]["success"].sum()


def test_smoke_run_killed_with_sigkill_mid_run_resumes_on_postgresql(pg, tmp_path):
    """SIGKILL leaves no chance to mark the run: it stays RUNNING with the rows written so
    far. `--resume` drops the rows past the last checkpoint and continues every counter."""
    url = pg.new_database()
    cfg = json.dumps({"epochs": 4, "observer": "state"})
    proc = subprocess.Popen(_cli("train", "--preset", "smoke", "--seed", "1", "--config", cfg,
                                 "--db", url, "--runs-dir", str(tmp_path / "runs")),
                            stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, text=True)
    try:
        deadline, run = time.time() + 180, None
        while time.time() < deadline and proc.poll() is None:
            runs = _runs(url)
            run = runs[0] if runs else None
            if run is not None and run.epochs_done >= 1 and run.episodes_done % 3:
                break  # past a checkpoint, inside an epoch
            time.sleep(0.05)
        assert proc.poll() is None, f"the run ended before it was killed: {proc.stderr.read()}"
        proc.send_signal(signal.SIGKILL)
        proc.wait(timeout=30)
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.wait()
    store = Store(url)
    (run,) = store.list_runs()
    assert run.status == "RUNNING" and 1 <= run.epochs_done < 4
    r = subprocess.run(_cli("train", "--resume", str(run.id), "--db", url),
                       capture_output=True, text=True, timeout=300)
    assert r.returncode == 0, r.stderr
    run = store.get_run(run.id)
    assert run.status == "FINISHED" and (run.epochs_done, run.episodes_done) == (4, 12)
    ep = store.epochs_frame([run.id])
    episodes = store.episodes_frame(run.id)
    assert ep["epoch"].tolist() == [1, 2, 3, 4]
    assert ep["episodes_total"].tolist() == [3, 6, 9, 12]
    assert episodes["episode"].tolist() == list(range(12))
    assert episodes["epoch"].tolist() == [e for e in (1, 2, 3, 4) for _ in range(3)]
    assert run.env_steps == int(episodes["steps"].sum()) == int(ep["env_steps_total"].iloc[-1])


def _runs(url):
    try:
        return Store(url).list_runs()
    except Exception:  # noqa: BLE001 - the schema may be half-created this instant
        return []


def test_two_writers_at_once_on_a_new_postgresql_database(pg, suite3, tmp_path):
    """A training run and an evaluation start together on a database that does not have its
    tables yet (both race to create them) and write their rows side by side."""
    url = pg.new_database()
    train = subprocess.Popen(_cli("train", "--preset", "smoke", "--seed", "2", "--config",
                                  '{"epochs": 2, "observer": "state"}', "--db", url,
                                  "--runs-dir", str(tmp_path / "runs")),
                             stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, text=True)
    evaluate = subprocess.Popen(_cli("eval", "--baseline", "direct", "--suite", str(suite3),
                                     "--trials", "3", "--db", url),
                                stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, text=True)
    for p in (train, evaluate):
        _, err = p.communicate(timeout=300)
        assert p.returncode == 0, err
    store = Store(url)
    (run,) = store.list_runs()
    assert run.status == "FINISHED" and len(store.episodes_frame(run.id)) == 6
    (ev,) = store.list_evaluations()
    assert ev.finished and ev.n_trials == 9
    df = store.trials_frame()
    assert not df.duplicated(["scenario_id", "trial"]).any()


def test_a_schema_1_postgresql_database_is_migrated(pg):
    """What vgpa before issue 14 made on PostgreSQL: today's tables without the columns
    schema 2 added, at version 1."""
    import psycopg
    from sqlalchemy.engine import make_url

    from vgpa_cli.db.engine import get_engine
    from vgpa_cli.db.models import MIGRATIONS

    url = pg.new_database()
    store = Store(url)
    rid = store.create_run("vgpa-smoke-s0-1", "vgpa", "smoke", {"epochs": 1}, 0, "runs/x")
    name = make_url(url).database
    get_engine(url).dispose()  # no pooled connection of ours in the way of ALTER TABLE
    with psycopg.connect(host=str(pg.socket_dir), user="vgpa", dbname=name,
                         autocommit=True) as conn:
        for table, column, _ in MIGRATIONS[2]:
            conn.execute(f"ALTER TABLE {table} DROP COLUMN {column}")
        conn.execute("UPDATE meta SET value = '1' WHERE key = 'schema_version'")
    store = Store(url)
    assert store.get_run(rid).world_config is None
    eid = store.create_evaluation("direct", "s", "state", 1, suite_hash="ef" * 32, shift="")
    assert store.get_evaluation(eid).suite_hash == "ef" * 32
    with psycopg.connect(host=str(pg.socket_dir), user="vgpa", dbname=name) as conn:
        version = conn.execute("SELECT value FROM meta WHERE key = 'schema_version'").fetchone()
    assert version == (str(SCHEMA_VERSION),)
