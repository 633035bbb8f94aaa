"""Issue 37: ids that mean what they say.

Every `eval:N` and `run:N` written in `docs/` and the README is an id of the committed record
(`results/vgpa-results.db`) naming what its sentence says, or is written `DB:eval:N` naming
another database (`runs/push_bench.db:eval:3`). The convention, checked here:

- the sentence that quotes `eval:N` names the record's method of evaluation N — as the
  record writes it, or for a bench's evaluation (`push-bench:NAME`, `ladder:NAME`) its NAME —
  and the split of its suite (`val`, `test`) as a word;
- the sentence that quotes `run:N` names the record's method of run N;
- a sentence is a table row, a line of a code block, or a sentence of a paragraph (a list
  item or a paragraph split after `.`, `!` or `?` before a capital, a backtick or a
  bracket); a method is named where it stands alone, not as part of a longer name, and
  `vgpa` as the command (`vgpa compare …`) does not name the method `vgpa`.

The push bench's JSONs in `results/push_bench/` carry the record's evaluation ids, and the
benches' `--table` regenerate their committed tables from the record.
"""

from __future__ import annotations

import json
import os
import re
import shutil
import subprocess
import sys
from pathlib import Path

import pytest

from vgpa_cli.db.store import Store

REPO = Path(__file__).resolve().parents[1]
RECORD = REPO / "results" / "vgpa-results.db"
ID = re.compile(r"(?<![\w.:/-])(eval|run):(\d+)\b")
BENCH_PREFIXES = ("push-bench:", "ladder:")
SENTENCE_END = re.compile(r"(?:(?<=[.!?]\*\*)|(?<=[.!?]))\s+(?=[A-Z`*(\[])")


def documents() -> list[Path]:
    return sorted((REPO / "docs").rglob("*.md")) + [REPO / "README.md"]


def sentences(text: str) -> list[tuple[int, str]]:
    """(line number, sentence) of a markdown text, as the module doc defines them."""
    out: list[tuple[int, str]] = []
    para: list[str] = []
    start = 0
    fence = code = False
    previous_blank = True

    def flush() -> None:
        nonlocal para
        if para:
            out.extend((start, s) for s in SENTENCE_END.split(" ".join(para)))
        para = []

    for n, line in enumerate(text.splitlines(), 1):
        stripped = line.strip()
        if stripped.startswith("```"):
            flush()
            fence = not fence
            continue
        code = fence or (line.startswith("    ") and (previous_blank or code)
                         and not para)
        previous_blank = not stripped
        if code or stripped.startswith("|"):
            flush()
            if stripped:
                out.append((n, stripped))
            continue
        if not stripped or re.match(r"(#+ |[-*] |\d+\. )", stripped):
            flush()
        if stripped:
            if not para:
                start = n
            para.append(stripped)
    flush()
    return out


def _commands() -> list[str]:
    import typer

    from vgpa_cli.cli.app import app

    return sorted(typer.main.get_command(app).commands)


def names(sentence: str, method: str, commands: list[str]) -> bool:
    """Whether `sentence` names `method` (the module doc's rule)."""
    text = re.sub(rf"\bvgpa (?=(?:{'|'.join(commands)})\b)", " ", sentence)
    wanted = [method] + [method[len(p):] for p in BENCH_PREFIXES if method.startswith(p)]
    return any(re.search(rf"(?<![\w\[-]){re.escape(m)}(?![\w\[-])", text) for m in wanted)


def quoted_ids() -> list[tuple[str, int, str, str, int, str]]:
    """(file, line, kind, sentence, id, what) for every id quoted in docs/ and the README."""
    found = []
    for path in documents():
        for line, sentence in sentences(path.read_text(encoding="utf-8")):
            for kind, number in ID.findall(sentence):
                found.append((str(path.relative_to(REPO)), line, kind, sentence, int(number)))
    return found


@pytest.fixture(scope="module")
def record():
    return Store(f"sqlite:///{RECORD}", create=False)


def test_the_sentence_rule_reads_markdown_as_meant():
    text = ("Intro line one. The `vgpa compare eval:7 eval:1` of vgpa-ibrl and\n"
            "scripted-push on test.\n\n| a | eval:3 test direct |\n\n    vgpa compare run:4\n"
            "- **Item.** It quotes run:2 (vgpa-ibrl).\n")
    got = sentences(text)
    assert [s for _, s in got] == [
        "Intro line one.", "The `vgpa compare eval:7 eval:1` of vgpa-ibrl and scripted-push "
        "on test.", "| a | eval:3 test direct |", "vgpa compare run:4", "- **Item.**",
        "It quotes run:2 (vgpa-ibrl)."]
    commands = ["compare", "eval"]
    assert names("`vgpa compare run:5`: run:5 of `vgpa`", "vgpa", commands)
    assert not names("`vgpa compare run:5 run:4`", "vgpa", commands)  # the command is no name
    assert not names("ibrl-chain-s0-actor on val", "push-bench:ibrl-chain-s0", commands)
    assert names("ibrl-chain-s0 on val", "push-bench:ibrl-chain-s0", commands)
    assert ID.findall("runs/push_bench.db:eval:3, eval:53,eval:57 and run:ID") == [
        ("eval", "53"), ("eval", "57")]


def test_every_id_quoted_in_the_docs_names_what_the_record_holds(record):
    evaluations = {e.id: e for e in record.list_evaluations()}
    runs = {r.id: r for r in record.list_runs()}
    commands = _commands()
    quoted = quoted_ids()
    assert len(quoted) >= 10  # the check reads what the docs quote
    wrong = []
    for path, line, kind, sentence, number in quoted:
        where = f"{path}:{line}: {kind}:{number}"
        if kind == "eval":
            ev = evaluations.get(number)
            if ev is None:
                wrong.append(f"{where} is no evaluation of the record")
                continue
            if not names(sentence, ev.method, commands):
                wrong.append(f"{where} is {ev.method}, which its sentence does not name")
            if not re.search(rf"\b{ev.suite_split}\b", sentence):
                wrong.append(f"{where} is on {ev.suite_split}, which its sentence does not say")
        else:
            run = runs.get(number)
            if run is None:
                wrong.append(f"{where} is no run of the record")
            elif not names(sentence, run.method, commands):
                wrong.append(f"{where} is {run.method}, which its sentence does not name")
    assert not wrong, "\n".join(wrong)


def test_the_check_catches_the_id_issue_37_found_wrong(record):
    """teacher.md once quoted `vgpa compare eval:7 eval:1` for DAgger from the privileged
    teacher against the scripted one on val: eval:7 is vgpa-ibrl on test."""
    ev = record.get_evaluation(7)
    sentence = ("DAgger from it harvests 96.9 % against the scripted teacher's 97.6 % on the "
                "same trials (`vgpa compare eval:7 eval:1`: −0.7 points).")
    assert ev.method == "vgpa-ibrl" and ev.suite_split == "test"
    assert not names(sentence, ev.method, _commands())
    assert not re.search(rf"\b{ev.suite_split}\b", sentence)


def test_the_push_bench_jsons_carry_the_record_s_evaluation_ids(record):
    evaluations = {e.id: e for e in record.list_evaluations()}
    files = sorted((REPO / "results" / "push_bench").glob("*.json"))
    assert len(files) >= 10
    for f in files:
        r = json.loads(f.read_text())
        sides = [(r, f.stem, f"choose push arm: {f.stem}")]
        if "actor" in r:
            sides.append((r["actor"], f.stem + "-actor", f"choose push arm: {f.stem} (RL actor)"))
        for doc, name, purpose in sides:
            ev = evaluations[doc["evaluation_id"]]
            assert (ev.method, ev.purpose, ev.suite) == (f"push-bench:{name}", purpose,
                                                         doc["suite"]), f.name
            trials = record.trials_frame([ev.id])
            assert trials["success"].mean() == pytest.approx(doc["summary"]["all"]["harvest"])


def _script(*argv: str, cwd: Path) -> subprocess.CompletedProcess:
    return subprocess.run([sys.executable, *argv], cwd=cwd, capture_output=True, text=True,
                          timeout=300, env={**os.environ, "PYTHONPATH": str(REPO)})


def test_push_bench_table_regenerates_the_record_s_table_from_the_record(tmp_path):
    shutil.copytree(REPO / "results" / "push_bench", tmp_path / "results" / "push_bench")
    shutil.copy(RECORD, tmp_path / "results" / "vgpa-results.db")
    p = _script(str(REPO / "benchmarks" / "push_bench.py"), "--table", cwd=tmp_path)
    assert p.returncode == 0, p.stderr
    assert (tmp_path / "results" / "push_bench" / "table.md").read_text() == (
        REPO / "results" / "push_bench" / "table.md").read_text()
    # a JSON whose id is another evaluation's is refused, naming the record's id
    f = tmp_path / "results" / "push_bench" / "dagger-chain-privileged-s0.json"
    f.write_text(f.read_text().replace('"evaluation_id": 55', '"evaluation_id": 7'))
    p = _script(str(REPO / "benchmarks" / "push_bench.py"), "--table", cwd=tmp_path)
    assert p.returncode == 2, p.stdout
    lines = p.stderr.strip().splitlines()
    assert len(lines) == 1 and "evaluation_id 7" in lines[0] and "eval:55" in lines[0]


def test_ladder_table_regenerates_the_record_s_table(tmp_path):
    shutil.copytree(REPO / "results" / "ladder", tmp_path / "results" / "ladder")
    p = _script(str(REPO / "benchmarks" / "ladder.py"), "--table", cwd=tmp_path)
    assert p.returncode == 0, p.stderr
    assert (tmp_path / "results" / "ladder" / "table.md").read_text() == (
        REPO / "results" / "ladder" / "table.md").read_text()


def test_every_ladder_json_names_a_record_evaluation_or_says_where_its_trials_were():
    """A ladder JSON's evaluation id is the record's (its method `ladder:LEARNER`, its suite
    the JSON's), or it is none and `working_evaluation` names the database that held them."""
    record = Store(f"sqlite:///{RECORD}")
    evaluations = {e.id: e for e in record.list_evaluations()}
    for f in sorted((REPO / "results" / "ladder").glob("*.json")):
        e = json.loads(f.read_text())["eval"]
        if e["evaluation_id"] is None:
            assert re.match(r"\S+\.db:eval:\d+", e["working_evaluation"]), f.name
            continue
        ev = evaluations[e["evaluation_id"]]
        assert (ev.method, ev.suite) == (f"ladder:{json.loads(f.read_text())['learner']}",
                                         e["suite"]), f.name


def test_a_ladder_evaluation_goes_into_the_record_and_its_json_carries_the_record_id(tmp_path):
    """A reference row of the ladder, run in a scratch folder: its evaluation is copied into
    that folder's record as it is made, and both JSONs carry the record's id."""
    (tmp_path / "scenarios").symlink_to(REPO / "scenarios")
    rec = tmp_path / "results" / "vgpa-results.db"
    rec.parent.mkdir()
    shutil.copy(RECORD, rec)
    before = len(Store(f"sqlite:///{rec}").list_evaluations())
    p = _script(str(REPO / "benchmarks" / "ladder.py"), "--learners", "none", "--rungs",
                "stand", "--val-scenes", "2", "--trials", "1", "--db",
                f"sqlite:///{tmp_path / 'work.db'}", cwd=tmp_path)
    assert p.returncode == 0, p.stderr
    doc = json.loads((tmp_path / "results" / "ladder" / "none-stand.json").read_text())
    assert doc == json.loads((tmp_path / "reports" / "ladder" / "none-stand.json").read_text())
    evs = Store(f"sqlite:///{rec}").list_evaluations()
    assert len(evs) == before + 1 and doc["eval"]["evaluation_id"] == evs[-1].id
    assert evs[-1].method == "ladder:none" and doc["eval"]["working_evaluation"].endswith(
        "work.db:eval:1")
