"""Issue 25: a learnt hierarchy's evaluation is the learnt hierarchy alone — no expert, no
scripted controller, no oracle and no privileged teacher acts or is asked (counted)."""

from __future__ import annotations

import shutil
from pathlib import Path

import pytest
from typer.testing import CliRunner

from vgpa_cli.cli.app import app

ROOT = Path(__file__).resolve().parents[1]


@pytest.fixture
def counted(monkeypatch):
    """Every way a scripted or privileged controller can act, wrapped to count its calls."""
    from vgpa_cli.teachers import experts, oracle, scripted
    from vgpa_cli.teachers import privileged as teacher

    calls = {"n": 0}

    def wrap(owner, name):
        real = getattr(owner, name)

        def counting(*a, **k):
            calls["n"] += 1
            return real(*a, **k)
        monkeypatch.setattr(owner, name, counting)

    for owner, name in ((experts, "push_expert_action"), (experts, "swallow_expert_action"),
                        (scripted.PlanController, "act"), (oracle.Oracle, "act"),
                        (oracle.Planner, "search"), (teacher.PrivilegedTeacher, "choose")):
        wrap(owner, name)
    return calls


def test_evaluating_the_shipped_policy_asks_no_expert(counted, tmp_path):
    suite = tmp_path / "suite"
    suite.mkdir()
    for sid in ("test-dense-000", "test-moderate-003"):
        shutil.copy(ROOT / "scenarios" / "test" / f"{sid}.json", suite)
    db = f"sqlite:///{tmp_path / 'v.db'}"
    # one process: the counter counts calls in this process (workers would act in theirs)
    r = CliRunner().invoke(app, ["eval", "--pretrained", "--suite", str(suite), "--trials", "1",
                                 "--workers", "1", "--db", db])
    assert r.exit_code == 0, r.output
    assert counted["n"] == 0
    # the counter does count: a scripted baseline on the same scenes calls its controller
    r = CliRunner().invoke(app, ["eval", "--baseline", "scripted-push", "--suite", str(suite),
                                 "--trials", "1", "--workers", "1", "--db", db])
    assert r.exit_code == 0, r.output
    assert counted["n"] > 0
