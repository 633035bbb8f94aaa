"""`vgpa runs list` fits the terminal (issue 21): the core columns uncut at 80 columns, more
on a wider one, all with --wide, one JSON object per run with --json."""

from __future__ import annotations

import json
import os
import subprocess
import sys
from pathlib import Path
from types import SimpleNamespace

import pytest
from typer.testing import CliRunner

from vgpa_cli.cli.app import app
from vgpa_cli.db import Store
from vgpa_cli.training.runner import run_name

RUNS = [("vgpa-demo", "FINISHED"), ("no-paes", "RUNNING"), ("no-vg", "KILLED"),
        ("vgpa", "FAILED"), ("hac", "FINISHED")]


@pytest.fixture()
def five_runs(tmp_path):
    """Five runs named as `vgpa train` names them on the `default` preset (the longest
    method names among them), with epochs and a heartbeat."""
    url = f"sqlite:///{tmp_path / 'runs.db'}"
    store = Store(url)
    names = []
    for seed, (method, status) in enumerate(RUNS):
        name = run_name(SimpleNamespace(method=method, preset="default", seed=seed))
        rid = store.create_run(name, method, "default", {"epochs": 100}, seed, f"runs/{name}")
        for epoch in (1, 2):
            store.add_epoch(rid, epoch=epoch, high_success=0.25 * epoch + 0.05 * seed,
                            low_success=0.5)
        store.heartbeat(rid, epochs_done=100, episodes_done=2000, env_steps=1_234_567)
        store.set_status(rid, status)
        names.append(name)
    return url, names


def _rows(output: str, names: list[str]) -> list[str]:
    lines = output.splitlines()
    found = [[ln for ln in lines if name in ln] for name in names]
    assert all(len(f) == 1 for f in found), output  # each run on one line, its name uncut
    return [f[0] for f in found]


def test_at_80_columns_the_core_columns_are_uncut_and_nothing_wraps(five_runs):
    url, names = five_runs
    env = {**os.environ, "COLUMNS": "80"}
    out = subprocess.run([sys.executable, "-m", "vgpa_cli.cli.app", "runs", "list", "--db", url],
                         capture_output=True, text=True, env=env, timeout=120,
                         cwd=Path(__file__).resolve().parents[1])
    assert out.returncode == 0, out.stderr
    lines = out.stdout.splitlines()
    assert max(len(ln) for ln in lines) <= 80, out.stdout
    assert len(lines) == 3 + len(names), out.stdout  # title, header, rule, one line per run
    header = lines[1].split()
    assert header[:6] == ["id", "name", "method", "seed", "status", "epochs"], lines[1]
    assert "val" in header and "…" not in out.stdout
    for seed, (row, (method, status)) in enumerate(zip(_rows(out.stdout, names), RUNS)):
        cells = row.split()
        assert cells[:6] == [str(seed + 1), names[seed], method, str(seed), status, "100"], row
        assert cells[6] == f"{100 * (0.5 + 0.05 * seed):.1f}"  # the last epoch's validation


def test_a_wider_terminal_adds_columns_and_wide_shows_all(five_runs, monkeypatch):
    url, names = five_runs
    monkeypatch.setenv("COLUMNS", "130")
    r = CliRunner().invoke(app, ["runs", "list", "--db", url])
    assert r.exit_code == 0, r.output
    assert "preset" in r.output and "heartbeat (UTC)" in r.output
    assert "env steps" not in r.output  # does not fit in 130
    assert max(len(ln) for ln in r.output.splitlines()) <= 130
    _rows(r.output, names)
    monkeypatch.setenv("COLUMNS", "80")
    r = CliRunner().invoke(app, ["runs", "list", "--db", url, "--wide"])
    assert r.exit_code == 0, r.output
    for head in ("preset", "episodes", "env steps", "started (UTC)", "heartbeat (UTC)"):
        assert head in r.output
    assert "1234567" in r.output and "…" not in r.output
    _rows(r.output, names)


def test_json_is_one_object_per_run(five_runs):
    url, names = five_runs
    r = CliRunner().invoke(app, ["runs", "list", "--db", url, "--json"])
    assert r.exit_code == 0, r.output
    objs = [json.loads(line) for line in r.output.splitlines()]
    assert [o["name"] for o in objs] == names
    first = objs[0]
    assert (first["id"], first["method"], first["status"], first["seed"]) == (
        1, "vgpa-demo", "FINISHED", 0)
    assert (first["last_epoch"], first["last_high_success"]) == (2, 0.5)
    assert first["config"] == {"epochs": 100} and first["env_steps"] == 1_234_567
    assert first["heartbeat_at"].startswith("20")  # ISO text


def test_a_narrow_terminal_cuts_only_the_names(five_runs, monkeypatch):
    url, names = five_runs
    monkeypatch.setenv("COLUMNS", "60")
    r = CliRunner().invoke(app, ["runs", "list", "--db", url])
    assert r.exit_code == 0, r.output
    lines = r.output.splitlines()
    assert max(len(ln) for ln in lines) <= 60 and len(lines) == 3 + len(names), r.output
    for line, (method, status) in zip(lines[3:], RUNS):
        assert f" {method} " in line and status in line
