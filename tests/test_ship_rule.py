"""The shipped seed follows a rule stated before the runs (`export/choice.py`): the highest
val harvest over all levels, ties by dense, then the lower seed — read from the recorded,
purpose-tagged val evaluations only; and the policy shipped with the package is the one the
rule picks from the committed record."""

from __future__ import annotations

import json
import shutil
from pathlib import Path

import pytest

from vgpa_cli.db.store import Store
from vgpa_cli.errors import VgpaError
from vgpa_cli.export.choice import candidates, choose_seed, purpose

ROOT = Path(__file__).resolve().parents[1]


def _run(store, method, seed):
    rid = store.create_run(f"{method}-s{seed}", method, "default", {"method": method}, seed,
                           "runs/x")
    store.set_status(rid, "FINISHED")
    return rid


def _val(store, rid, method, wins, why, suite_hash="v" * 64, perception="state"):
    """A finished val evaluation whose trials succeed as `wins` says: {level: [0/1, ...]}."""
    eid = store.create_evaluation(method, "scenarios/val", perception, 3, run_id=rid,
                                  suite_hash=suite_hash, suite_split="val", purpose=why)
    for level, outcomes in wins.items():
        for k, ok in enumerate(outcomes):
            store.add_trial(eid, scenario_id=f"val-{level}-{k // 3:03d}", level=level,
                            trial=k % 3, success=ok, failure_reason=None if ok else "timeout",
                            harvest_time_s=1.0, sim_time_s=1.0, compute_time_s=0.0, steps=9)
    store.finish_evaluation(eid)
    return eid


def test_the_rule_on_hand_made_evaluations(tmp_path):
    store = Store(f"sqlite:///{tmp_path / 'r.db'}")
    m, why = "vgpa-ibrl", purpose("vgpa-ibrl")
    a, b, c, d = (_run(store, m, s) for s in (0, 1, 2, 3))
    _val(store, a, m, {"slight": [1, 1, 1], "dense": [1, 0, 0]}, why)   # 4/6, dense 1/3
    _val(store, b, m, {"slight": [1, 1, 0], "dense": [1, 1, 0]}, why)   # 4/6, dense 2/3
    _val(store, c, m, {"slight": [1, 1, 1], "dense": [1, 1, 1]}, None)  # a report: no vote
    _val(store, d, m, {"slight": [1, 1, 1], "dense": [1, 1, 1]}, why, perception="camera")
    assert [x.seed for x in candidates(store, m, "v" * 64)] == [1, 0]
    assert choose_seed(store, m, "v" * 64).run_id == b  # the tie went to dense
    e = _run(store, m, 4)  # the same harvest and dense as seed 1: the lower seed wins
    _val(store, e, m, {"slight": [1, 1, 0], "dense": [1, 1, 0]}, why)
    assert choose_seed(store, m, "v" * 64).seed == 1
    with pytest.raises(VgpaError, match="no finished vgpa-dagger run"):
        choose_seed(store, "vgpa-dagger", "v" * 64)
    with pytest.raises(VgpaError):  # another suite's content: none of them count
        choose_seed(store, m, "w" * 64)


def test_the_shipped_seed_is_the_rules_choice_from_the_committed_record(tmp_path):
    """Re-derived from `results/vgpa-results.db`: the shipped run is the rule's choice among
    the runs its meta.json says competed (five seeds), from their recorded val evaluations,
    and every figure the meta quotes for them is the record's."""
    from vgpa_cli.methods.vgpa.pretrained import load_pretrained
    from vgpa_cli.scenarios.io import load_suite
    from vgpa_cli.suites import suite_hash

    copy = tmp_path / "record.db"
    shutil.copy(ROOT / "results" / "vgpa-results.db", copy)
    store = Store(f"sqlite:///{copy}")
    meta = load_pretrained().meta
    choice = meta["choice"]
    val = suite_hash(load_suite(ROOT / "scenarios" / "val"))
    assert choice["suite_hash"] == val and choice["purpose"] == purpose(meta["method"])
    ids = [c["run_id"] for c in choice["candidates"]]
    field = candidates(store, meta["method"], val, ids)
    assert len({c.seed for c in field}) == 5 and len(field) == len(ids)
    assert [(c.run_id, c.seed, c.evaluation_id, c.trials) for c in field] == [
        (c["run_id"], c["seed"], c["evaluation_id"], c["trials"]) for c in choice["candidates"]]
    chosen = choose_seed(store, meta["method"], val, ids)
    shipped = store.find_run(meta["run"])
    assert chosen.evaluation_id == choice["chosen_evaluation"]
    assert (chosen.run_id, chosen.seed) == (shipped.id, meta["seed"]), json.dumps(
        [c.__dict__ for c in field])


def test_ship_runs_chooses_among_the_named_runs_only(tmp_path):
    """`vgpa ship --runs A,B`: only those runs compete (a method's other finished runs —
    an older pipeline's, whose folders may be gone — are neither evaluated nor chosen); a
    bad list or a run that is not the method's is one line, exit 2."""
    from typer.testing import CliRunner

    from vgpa_cli.cli.app import app
    from vgpa_cli.scenarios.io import load_suite
    from vgpa_cli.suites import suite_hash

    url = f"sqlite:///{tmp_path / 'r.db'}"
    store = Store(url)
    m, why = "vgpa-dagger", purpose("vgpa-dagger")
    val = suite_hash(load_suite(ROOT / "scenarios" / "val"))
    a, b, c = (_run(store, m, s) for s in (0, 1, 2))
    _val(store, a, m, {"dense": [1, 0, 0]}, why, suite_hash=val)
    _val(store, b, m, {"dense": [1, 1, 0]}, why, suite_hash=val)
    _val(store, c, m, {"dense": [1, 1, 1]}, why, suite_hash=val)  # best, but not competing
    other = _run(store, "vgpa-ibrl", 0)

    def ship(*extra):
        return CliRunner().invoke(app, ["ship", "--method", m, "--suite",
                                        str(ROOT / "scenarios" / "val"), "--db", url,
                                        "--dry-run", *extra])

    r = ship("--runs", f"{a},{b}")
    assert r.exit_code == 0, r.output
    assert f"chosen: run {b} (seed 1)" in r.output
    assert f"chosen: run {c} (seed 2)" in ship().output  # every run of the method competes
    for bad in ("1,x", f"{a},{other}"):
        r = ship("--runs", bad)
        assert r.exit_code == 2 and "--runs" in r.output and "Traceback" not in r.output
