"""The committed record (`results/vgpa-results.db`), the README written from it, and help
that reads as paragraphs at 80 columns."""

from __future__ import annotations

import shutil
import sqlite3
from pathlib import Path

import pytest
from typer.testing import CliRunner

from tests.conftest import THREE, copy_scenes, hand_eval
from vgpa_cli.cli.app import app
from vgpa_cli.db import Store
from vgpa_cli.reports.headline import BEGIN, END, HEADLINE_FILE, section
from vgpa_cli.scenarios.io import load_suite

ROOT = Path(__file__).resolve().parents[1]
RECORD = ROOT / "results" / "vgpa-results.db"
README = ROOT / "README.md"


def _run(store, method, seed, epochs=4, status="FINISHED"):
    rid = store.create_run(f"{method}-smoke-s{seed}-20260101T000000", method, "smoke",
                           {"epochs": epochs}, seed, f"runs/{method}-s{seed}")
    for e in range(1, epochs + 1):
        store.add_epoch(rid, epoch=e, high_success=0.1 * e, low_success=0.2 * e)
    store.set_status(rid, status)
    return rid


@pytest.fixture()
def record_copy(tmp_path):
    """The committed record, copied (reading it must not touch the repository's file)."""
    dst = tmp_path / "record.db"
    shutil.copy(RECORD, dst)
    return f"sqlite:///{dst}"


def test_the_record_is_committed_small_and_holds_the_headline_evaluations():
    assert RECORD.is_file() and RECORD.stat().st_size < 20 * 2**20
    con = sqlite3.connect(f"file:{RECORD}?mode=ro", uri=True)
    try:
        tables = {r[0] for r in con.execute("SELECT name FROM sqlite_master WHERE type='table'")}
        assert {"runs", "epochs", "evaluations", "trials"} <= tables
        methods = {r[0] for r in con.execute("SELECT method FROM evaluations WHERE finished")}
        assert {"direct", "scripted-push", "oracle"} <= methods
        assert con.execute("SELECT COUNT(*) FROM episodes").fetchone() == (0,)
    finally:
        con.close()


def test_report_on_the_record_regenerates_the_readmes_table(record_copy, tmp_path):
    """`vgpa report --db sqlite:///results/vgpa-results.db --out DIR` writes DIR/headline.md:
    exactly the README's "Where it stands" table."""
    out = tmp_path / "rep"
    r = CliRunner().invoke(app, ["report", "--db", record_copy, "--out", str(out)])
    assert r.exit_code == 0, r.output
    assert (out / HEADLINE_FILE).read_text(encoding="utf-8").strip() == section(
        README.read_text(encoding="utf-8"))


def test_results_readme_writes_between_the_markers_only(record_copy, tmp_path):
    readme = tmp_path / "README.md"
    readme.write_text(f"# x\n\nbefore\n\n{BEGIN}\nold figures\n{END}\n\nafter\n")
    r = CliRunner().invoke(app, ["results", "readme", "--db", record_copy, "--readme",
                                 str(readme)])
    assert r.exit_code == 0, r.output
    text = readme.read_text()
    assert text.startswith("# x\n\nbefore\n\n" + BEGIN) and text.endswith(END + "\n\nafter\n")
    assert section(text) == section(README.read_text(encoding="utf-8"))
    readme.write_text("no markers\n")
    r = CliRunner().invoke(app, ["results", "readme", "--db", record_copy, "--readme",
                                 str(readme)])
    assert r.exit_code == 2 and len(r.output.strip().splitlines()) == 1
    assert r.output.startswith("error: ") and "where-it-stands" in r.output


def test_results_add_copies_runs_and_evaluations_once(tmp_path):
    """Runs come with their epochs and finished evaluations, evaluations with their trials
    and their run; what the record holds already is kept, not doubled; episodes stay
    behind; an unfinished run is refused in one line."""
    scen = load_suite(copy_scenes(tmp_path / "scenarios" / "test", THREE))
    src_url, dst_url = f"sqlite:///{tmp_path / 'work.db'}", f"sqlite:///{tmp_path / 'r.db'}"
    src = Store(src_url)
    vgpa = _run(src, "vgpa", 0, epochs=5)
    src.add_episodes(vgpa, [{"epoch": 1, "episode": 0, "scenario_id": "x", "level": "dense",
                             "success": 1}])
    ev_run = hand_eval(src, "vgpa", scen, None, (1, 0, 1), run_id=vgpa)
    direct = hand_eval(src, "direct", scen, None, (1, 1, 0))
    other = hand_eval(src, "scripted-push", scen, None, (1, 1, 1))
    running = _run(src, "hac", 1, status="RUNNING")
    runner = CliRunner()
    args = ["results", "add", "--db", src_url, "--to", dst_url]
    r = runner.invoke(app, [*args, "--run", str(vgpa), "--evaluation", str(direct)])
    assert r.exit_code == 0, r.output
    assert "1 run(s) and 2 evaluation(s) copied" in " ".join(r.output.split())
    dst = Store(dst_url)
    (run,) = dst.list_runs()
    assert run.name == src.get_run(vgpa).name and run.epochs_done == src.get_run(vgpa).epochs_done
    assert dst.epochs_frame()["epoch"].tolist() == [1, 2, 3, 4, 5]
    assert dst.episodes_frame(run.id).empty
    evals = {e.method: e for e in dst.list_evaluations()}
    assert set(evals) == {"vgpa", "direct"} and evals["vgpa"].run_id == run.id
    t_src = src.trials_frame([ev_run])[["scenario_id", "trial", "success"]]
    t_dst = dst.trials_frame([evals["vgpa"].id])[["scenario_id", "trial", "success"]]
    assert t_src.values.tolist() == t_dst.values.tolist()
    r = runner.invoke(app, [*args, "--evaluation", str(ev_run), "--evaluation", str(other)])
    assert r.exit_code == 0, r.output
    said = " ".join(r.output.split())
    assert "0 run(s) and 1 evaluation(s) copied, 1 run(s) and 1 evaluation(s) were there" in said
    assert len(dst.list_runs()) == 1 and len(dst.list_evaluations()) == 3
    for bad, line in ((["--run", str(running)], "is not finished"),
                      (["--run", "99"], "unknown run id 99"), ([], "give at least one")):
        r = runner.invoke(app, [*args, *bad])
        assert r.exit_code == 2 and len(r.output.strip().splitlines()) == 1, r.output
        assert line in r.output


def test_the_readme_is_a_reference_under_300_lines():
    text = README.read_text(encoding="utf-8")
    assert len(text.splitlines()) < 300
    for part in ("make demo", "make test", "vgpa train --method vgpa-ibrl", "index.html",
                 BEGIN, END):
        assert part in text, part


def test_help_reads_as_paragraphs_at_80_columns():
    """`COLUMNS=80 vgpa eval --help` (and every command's): no sentence broken across a
    line with a ragged short line — each paragraph's lines but its last fill the width —
    and no text eaten as markup (`[pretrained]`, `<run>`); --pretrained's help is current."""
    import typer.main

    commands = []

    def walk(cmd, path):
        commands.append(path)
        for name, sub in getattr(cmd, "commands", {}).items():
            walk(sub, [*path, name])
    walk(typer.main.get_command(app), [])
    for path in commands:
        out = CliRunner().invoke(app, [*path, "--help"], env={"COLUMNS": "80"},
                                 terminal_width=80).output
        text = out.split("╭", 1)[0]
        paragraphs: list[list[str]] = [[]]
        for line in text.splitlines():
            if line.strip():
                paragraphs[-1].append(line.rstrip())
            elif paragraphs[-1]:
                paragraphs.append([])
        for lines in paragraphs:
            if lines and lines[0].lstrip().startswith(("Example", "Usage")):
                continue  # a long command wraps where it must
            for line in lines[:-1]:
                assert len(line) >= 60, (path, line, lines)
        if path == ["eval"]:
            assert "<method>[pretrained]" in " ".join(text.split())
            assert "seed-0" not in out and "meta.json names the run" in " ".join(out.split())
        if path == ["train"]:
            assert "runs/<run>/checkpoint" in text


def test_the_demo_page_shows_the_records_figures_and_a_decided_claim(record_copy, tmp_path):
    """`make demo`'s `vgpa report --html --record sqlite:///results/vgpa-results.db`: the
    page's committed record evaluates at least one of the paper's claims, and its Fig. 2
    is drawn from the record's runs — more than a smoke run's two epochs — once the record
    holds trained runs."""
    import pandas as pd

    demo = f"sqlite:///{tmp_path / 'demo.db'}"
    hand_eval(Store(demo), "direct", load_suite(copy_scenes(tmp_path / "s", THREE)), None,
              (1, 0, 1))
    out = tmp_path / "reports"
    r = CliRunner().invoke(app, ["report", "--db", demo, "--out", str(out), "--html",
                                 "--record", record_copy])
    assert r.exit_code == 0, r.output
    html = (out / "index.html").read_text(encoding="utf-8")
    assert 'id="record"' in html and "what was run here" in html
    claims = (out / "record" / "comparison.md").read_text().split("## Claims", 1)[1]
    decided = [line for line in claims.splitlines() if line.startswith("- ") and any(
        v in line for v in (": holds", ": contradicted", ": undecided"))]
    assert decided, claims
    curve = pd.read_csv(out / "record" / "comparison_curves.csv")
    if curve.empty:
        pytest.xfail("the record holds no trained runs yet: issue 25's runs go in with "
                     "`vgpa results add`, and then its Fig. 2 is theirs")
    assert curve[curve["method"].isin(["vgpa", "hac"])]["epoch"].max() > 2
    assert 'src="record/fig2_vgpa_vs_hac.png"' in html


def test_the_headline_keeps_each_camera_calibration_on_its_own_row(tmp_path):
    """A cup-calibrated evaluation is a row of its own, beside the uncalibrated one, and a
    shifted evaluation of the same method is in neither (the headline is unshifted)."""
    from vgpa_cli.reports.headline import headline

    store = Store(f"sqlite:///{tmp_path / 'h.db'}")
    scen = load_suite(copy_scenes(tmp_path / "scenarios" / "test", THREE))
    hand_eval(store, "scripted-push", scen, None, (1, 0, 1))
    hand_eval(store, "scripted-push", scen, None, (1, 1, 1), calibrate="cup")
    hand_eval(store, "scripted-push", scen, "camera-pose", (0, 0, 0), calibrate="cup")
    rows = {line.split(" | ")[0].lstrip("| "): line for line in
            headline(store.trials_frame()).splitlines() if line.startswith("| scripted")}
    assert set(rows) == {"scripted-push", "scripted-push [calibrate cup]"}, rows
    assert rows["scripted-push"].endswith("**66.7** |")
    assert rows["scripted-push [calibrate cup]"].endswith("**100.0** |")
