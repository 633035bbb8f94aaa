"""Replay buffers on disk by what changed (`vgpa_cli.rowfile`, issue 36): a save writes the
rows written since the last one, in place and around the ring, and a load reads back exactly
what the checkpoint counts — whatever was written after it."""

from __future__ import annotations

import numpy as np

from vgpa_cli.rowfile import RowLog, log_dir, read_rows, write_rows


def _ring(size: int, width: int = 3):
    return {"x": np.zeros((size, width), np.float32), "i": np.zeros(size, np.int64)}


def _put(ring, pos: int, value: float) -> int:
    ring["x"][pos] = value
    ring["i"][pos] = int(value * 10)
    return (pos + 1) % len(ring["i"])


def test_saves_write_what_changed_and_loads_read_what_was_committed(tmp_path):
    folder = tmp_path / "run" / "checkpoint-new" / "part"
    assert log_dir(folder) == (tmp_path / "run" / "checkpoint-log" / "part").resolve()
    ring, pos, written, log = _ring(8), 0, 0, None
    sizes = []
    for step in range(23):  # around the ring of 8 almost three times
        pos = _put(ring, pos, step + 0.5)
        written += 1
        if step % 3 == 2:
            before = (log_dir(folder) / "x.bin").stat().st_size if log else 0
            log = write_rows(folder, ring, log, pos=pos, full=written >= 8, written=written)
            sizes.append((log_dir(folder) / "x.bin").stat().st_size - before)
            back = read_rows(folder, RowLog.from_json(log.to_json()))
            n = log.rows
            assert n == (8 if written >= 8 else pos)
            np.testing.assert_array_equal(back["x"], ring["x"][:n])
            np.testing.assert_array_equal(back["i"], ring["i"][:n])
    assert sizes[0] == 3 * 3 * 4  # the first save: three rows of three float32
    assert max(sizes) <= 8 * 3 * 4


def test_a_save_after_the_last_commit_does_not_reach_the_load(tmp_path):
    folder = tmp_path / "checkpoint" / "p"
    ring, pos = _ring(10), 0
    for v in range(4):
        pos = _put(ring, pos, v + 1.0)
    committed = write_rows(folder, ring, None, pos=pos, full=False, written=4)
    for v in range(3):  # rows written after the commit (a kill before the next one)
        pos = _put(ring, pos, 9.0)
    write_rows(folder, ring, committed, pos=pos, full=False, written=7)
    back = read_rows(folder, committed)
    np.testing.assert_array_equal(back["x"][:, 0], [1.0, 2.0, 3.0, 4.0])


def test_rows_that_may_still_change_are_written_again(tmp_path):
    folder = tmp_path / "checkpoint" / "p"
    ring, pos = _ring(10), 0
    for v in range(5):
        pos = _put(ring, pos, v + 1.0)
    log = write_rows(folder, ring, None, pos=pos, full=False, written=5, settled=3)
    ring["i"][3:5] = 99  # an open episode's rows, settled later
    log = write_rows(folder, ring, log, pos=pos, full=False, written=5)
    np.testing.assert_array_equal(read_rows(folder, log)["i"], ring["i"][:5])
