"""Settings in parts (issue 30): every run stored before them — the committed record's — and
every config file of that time still loads, through `training.migrate`; `vgpa runs show` of
such a run prints today's names; the parts round-trip."""

from __future__ import annotations

import json
import shutil
from pathlib import Path

import pytest
from typer.testing import CliRunner

from vgpa_cli.cli.app import app
from vgpa_cli.db.store import Store
from vgpa_cli.training.config import TrainConfig, config_from_dict
from vgpa_cli.training.methods import check_consistent, differences, method_of
from vgpa_cli.training.migrate import RENAMED, claims_of, is_flat, migrate, new_name

ROOT = Path(__file__).resolve().parents[1]
RECORD = ROOT / "results" / "vgpa-results.db"


@pytest.fixture(scope="module")
def record(tmp_path_factory):
    """A copy of the committed record (opening it may migrate its schema: never the file)."""
    copy = tmp_path_factory.mktemp("record") / "record.db"
    shutil.copy(RECORD, copy)
    return Store(f"sqlite:///{copy}")


def test_every_run_of_the_committed_record_loads_as_parts_under_its_own_method(record):
    runs = record.list_runs()
    flat_runs = [r for r in runs if is_flat(r.config)]  # those stored before the parts
    assert flat_runs and len(flat_runs) < len(runs)  # the record holds both layouts
    for r in runs:
        cfg = config_from_dict(r.config)
        assert cfg.method == r.method and cfg.seed == r.seed
        check_consistent(cfg, claims_of(r.config))  # what it trained is what its name says
        assert method_of(cfg, claims_of(r.config)) == r.method
        assert config_from_dict(cfg.to_dict()) == cfg  # the parts layout round-trips
        if not is_flat(r.config):
            continue
        flat = r.config
        # every old field is where the map says, with its value
        for old, path in RENAMED.items():
            if old not in flat or path.startswith("start.") or flat[old] == "":
                continue
            part, name = path.split(".")
            value = getattr(getattr(cfg, part), name)
            assert list(value) == list(flat[old]) if isinstance(value, tuple) \
                else value == flat[old], old
        if flat.get("imitation") == "dagger":
            assert cfg.start.imitation.iterations == flat["dagger_iterations"]
            assert (cfg.start.finetune.arm if cfg.start.finetune else "") == \
                flat.get("push_finetune", "")
        else:
            assert cfg.start is None


def test_runs_show_of_an_old_run_prints_the_new_names(record):
    r = next(r for r in record.list_runs() if r.method == "vgpa-ibrl")
    shown = CliRunner().invoke(app, ["runs", "show", str(r.id), "--db", record.url]).output
    assert "low.net" in shown and "start.imitation" in shown and "low_net" not in shown
    rows = differences(r.config, r.world_config, r.settings_from)
    assert ("low.net", (256, 256, 256), "method") in rows
    assert all(not k.startswith(("low_", "high_", "dagger_")) for k, _, _ in rows)


def test_report_reads_the_committed_record(tmp_path, record):
    res = CliRunner().invoke(app, ["report", "--db", record.url, "--out", str(tmp_path)])
    assert res.exit_code == 0, res.output
    assert (tmp_path / "headline.md").is_file()


def test_an_old_config_file_loads_and_its_identity_is_checked(tmp_path):
    from vgpa_cli.errors import VgpaError
    from vgpa_cli.training.methods import resolve_settings

    old = tmp_path / "old.toml"
    old.write_text('low_net = [256, 256, 256]\nhigh_gamma = 0.99\nhigh_returns = "option"\n'
                   'initiation_sets = true\nimitation = "dagger"\npush_finetune = "ibrl"\n'
                   'low_updates = false\ncurriculum = false\n[world.task]\n'
                   'push_goal = "chain"\n')
    assert resolve_settings("vgpa-ibrl", "default", old).train == \
        resolve_settings("vgpa-ibrl", "default").train
    with pytest.raises(VgpaError, match="that is method 'vgpa-ibrl'"):
        resolve_settings("vgpa-dagger", "default", old)


def test_migrate_leaves_out_a_start_its_switches_turned_off():
    parts, claims = migrate({"method": "vgpa", "demo": False, "demo_batch": 8,
                             "imitation": "", "dagger_iterations": 40, "low_level_from": "",
                             "push_finetune": "", "finetune_trials": 2500, "paes": True,
                             "vision_guidance": True, "critic_pretrain_steps": 2000})
    assert parts == {"method": "vgpa", "low": {"demo_batch": 8}}
    assert claims["paes"] is True and claims["vision_guidance"] is True
    # a partial file that does not mention a switch keeps the budgets it gives
    assert migrate({"dagger_iterations": 10})[0] == {"start": {"imitation": {"iterations": 10}}}
    assert new_name("low_net") == "low.net" and new_name("imitation") == "start.imitation"
    assert TrainConfig().start is None


def test_the_shipped_policys_config_loads_as_its_method():
    """Whichever layout it was stored in (issue 25's policy flat, later ones in parts)."""
    from vgpa_cli.methods.vgpa.pretrained import load_pretrained

    shipped = load_pretrained()
    s = shipped.settings
    assert s.method == shipped.meta["method"]
    check_consistent(s, claims_of(shipped.config))
    assert method_of(s, claims_of(shipped.config)) == s.method
    if s.method == "vgpa-ibrl":
        assert s.start.finetune.arm == "ibrl"
    assert s.high.initiation_sets and json.dumps(s.to_dict())
