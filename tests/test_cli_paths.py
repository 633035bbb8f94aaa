"""Bad paths are one line and exit code 2 (issue 21): every command's --db, --out, --suite
and --config (and the other paths it takes) against a file where a folder is needed, a folder
where a file is needed, and no permission — before any work is done."""

from __future__ import annotations

import os

import pytest
from typer.testing import CliRunner

from tests.conftest import COMMITTED, THREE, copy_scenes
from vgpa_cli.cli.app import app
from vgpa_cli.db import Store

SCENE = str(COMMITTED / "test" / "test-slight-000.json")


@pytest.fixture()
def paths(tmp_path, monkeypatch):
    """A file, a folder, a small test suite, a small training suite and databases: one
    new with nothing in it, one a zero-byte file. The commands run in `tmp_path`, so a
    default path (runs/, reports/) is never one of the checkout's."""
    monkeypatch.chdir(tmp_path)
    (tmp_path / "file").write_text("not a folder\n")
    (tmp_path / "folder").mkdir()
    empty = f"sqlite:///{tmp_path / 'empty.db'}"
    Store(empty)
    (tmp_path / "zero.db").write_bytes(b"")
    return {"tmp": tmp_path, "file": str(tmp_path / "file"), "folder": str(tmp_path / "folder"),
            "suite": str(copy_scenes(tmp_path / "suite", THREE)),
            "train": str(copy_scenes(tmp_path / "train", ["train-slight-000"], split="train")),
            "db_under_file": f"sqlite:///{tmp_path / 'file' / 'x.db'}",
            "db_folder": f"sqlite:///{tmp_path / 'folder'}",
            "db_missing": f"sqlite:///{tmp_path / 'missing.db'}",
            "db_empty": empty, "db_zero": f"sqlite:///{tmp_path / 'zero.db'}",
            "out": str(tmp_path / "out")}


def _one_line_error(args, expected):
    r = CliRunner().invoke(app, [str(a) for a in args])
    assert r.exit_code == 2, (args, r.output, r.exception)
    lines = r.output.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith("error: "), (args, r.output)
    assert expected in lines[0], (args, lines[0])
    return lines[0]


# (command, expected words); {name} is filled from the `paths` fixture
CASES = [
    # the case: a SQLite --db whose folder cannot be made (some/file is a file)
    (["eval", "--baseline", "direct", "--suite", "{suite}", "--db", "{db_under_file}"],
     "file is a file, not a folder"),
    (["eval", "--baseline", "direct", "--suite", "{suite}", "--db", "{db_folder}"],
     "it is a folder, not a file"),
    (["eval", "--baseline", "direct", "--suite", "{file}", "--db", "{db_empty}"],
     "not valid JSON"),
    (["eval", "--baseline", "direct", "--suite", "{folder}", "--db", "{db_empty}"],
     "no scenario files"),
    (["eval", "--baseline", "direct", "--suite", "{suite}", "--world", "{folder}", "--db",
      "{db_missing}"], "--world"),
    (["train", "--preset", "smoke", "--runs-dir", "{out}", "--db", "{db_under_file}"],
     "is a file, not a folder"),
    (["train", "--preset", "smoke", "--config", "{folder}"], "it is a folder, not a file"),
    (["train", "--preset", "smoke", "--runs-dir", "{file}"], "--runs-dir"),
    (["train", "--preset", "smoke", "--scenarios", "{file}"], "it is a file, not a folder"),
    (["sweep", "--methods", "vgpa", "--seeds", "0", "--preset", "smoke", "--runs-dir", "{out}",
      "--db", "{db_under_file}"], "is a file, not a folder"),
    (["sweep", "--methods", "vgpa", "--seeds", "0", "--config", "{folder}"], "--config"),
    (["report", "--out", "{file}", "--db", "{db_empty}"], "it is a file, not a folder"),
    (["report", "--out", "{file}/sub", "--db", "{db_empty}"], "so no folder can be made there"),
    (["report", "--out", "{out}", "--db", "{db_under_file}"], "no such file"),
    (["report", "--out", "{out}", "--db", "{db_missing}"], "no database at"),
    (["report", "--out", "{out}", "--db", "{db_folder}"], "it is a folder"),
    (["report", "--out", "{out}", "--db", "{db_empty}"], "holds no runs and no evaluations"),
    (["report", "--out", "{out}", "--db", "{db_zero}"], "not a vgpa results database"),
    (["report", "--out", "{out}", "--db", "{db_missing}", "--html"], "no database at"),
    (["report", "--out", "{out}", "--db", "{db_empty}", "--html"], "holds no runs"),
    (["report", "--out", "{file}", "--db", "{db_empty}", "--html"], "it is a file"),
    (["runs", "list", "--db", "{db_missing}"], "no database at"),
    (["runs", "list", "--db", "nosuchdialect://x/y"], "cannot use database URL"),
    (["runs", "show", "1", "--db", "{db_folder}"], "it is a folder"),
    (["scenarios", "gen", "--out", "{file}"], "it is a file, not a folder"),
    (["scenarios", "show", SCENE, "--png", "{folder}"], "it is a folder, not a file"),
    (["scenarios", "show", SCENE, "--png", "{file}/x.png"], "is a file, not a folder"),
    (["scenarios", "list", "{folder}"], "no scenario files"),
    (["render", "--baseline", "direct", "--scenario", SCENE, "--out", "{folder}"],
     "it is a folder, not a file"),
    (["render", "--baseline", "direct", "--scenario", "{folder}"], "no such scenario file"),
    (["demos", "--suite", "{train}", "--out", "{folder}"], "it is a folder, not a file"),
    (["export", "--pretrained", "--out", "{file}"], "it is a file, not a folder"),
    (["export", "--run", "1", "--out", "{out}", "--db", "{db_missing}"], "no database at"),
    (["detector", "dataset", "--suite", "{train}", "--out", "{file}", "--images", "2"],
     "it is a file, not a folder"),
    (["detector", "train", "--data", "{folder}"], "no such dataset YAML"),
    (["detector", "train", "--data", "{file}", "--out", "{file}"], "it is a file, not a folder"),
]


@pytest.mark.parametrize("args,expected", CASES, ids=[" ".join(a[:2]) + f" #{i}"
                                                      for i, (a, _) in enumerate(CASES)])
def test_a_bad_path_is_one_line_and_exit_2(paths, args, expected):
    _one_line_error([a.format(**paths) for a in args], expected)


def test_nothing_is_made_by_a_command_that_fails_on_its_paths(paths):
    tmp = paths["tmp"]
    _one_line_error(["report", "--out", paths["out"], "--db", paths["db_missing"]],
                    "no database at")
    _one_line_error(["eval", "--baseline", "direct", "--suite", paths["suite"], "--world",
                     paths["folder"], "--db", paths["db_missing"]], "--world")
    assert not (tmp / "missing.db").exists() and not (tmp / "out").exists()
    assert not (tmp / "runs").exists() and not (tmp / "reports").exists()


def test_a_path_fault_no_command_checked_is_one_line_too(paths, monkeypatch):
    """The safety net: an OSError of the three faults from deep inside is the user's file
    system, shown as one line (VGPA_DEBUG=1 shows the traceback)."""
    import vgpa_cli.reports.table1 as table1

    def boom(*_a, **_k):
        raise IsADirectoryError(21, "Is a directory", "reports/table1.md")

    rid = Store(paths["db_empty"]).create_run("r", "vgpa", "smoke", {}, 0, "runs/r")
    assert rid == 1
    monkeypatch.setattr(table1, "write_table1", boom)
    line = _one_line_error(["report", "--out", paths["out"], "--db", paths["db_empty"]],
                           "Is a directory")
    assert line == "error: Is a directory: reports/table1.md"


@pytest.mark.skipif(os.geteuid() == 0, reason="root bypasses file permissions, so a folder "
                    "without write permission is writable here; the file-where-a-folder-is-"
                    "needed cases above cover paths that cannot be made")
def test_no_permission_is_one_line(paths):
    ro = paths["tmp"] / "ro"
    ro.mkdir()
    ro.chmod(0o500)
    try:
        _one_line_error(["report", "--out", ro / "rep", "--db", paths["db_empty"]],
                        "no permission to make a folder")
        _one_line_error(["eval", "--baseline", "direct", "--suite", paths["suite"], "--db",
                         f"sqlite:///{ro / 'sub' / 'x.db'}"], "no permission")
        _one_line_error(["scenarios", "gen", "--out", ro], "no permission to write in it")
    finally:
        ro.chmod(0o700)
