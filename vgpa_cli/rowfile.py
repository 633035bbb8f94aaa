"""Replay buffers on disk, written by what changed since the last checkpoint.

A checkpoint used to hold every replay buffer whole, written again at every epoch: the
buffers grow by an epoch's transitions, so a run wrote O(epochs²) bytes — 16 % of a `vgpa`
`default` training went to it (issue 36's profile), DIOL's compressed buffer most of it.
Here a buffer's arrays live in one file per field beside the checkpoints (`log_dir`: the
checkpoint folder's sibling `checkpoint-log`, which the swap of checkpoints leaves alone),
and a save writes only the rows written since the last one, in place (`write_rows`). What
a checkpoint itself keeps is how many rows count and where the ring stood (`RowLog`), so a
kill while the rows are written leaves the previous checkpoint readable: its own count
never reaches rows it did not commit.
"""

from __future__ import annotations

import json
from dataclasses import asdict, dataclass, field
from pathlib import Path

import numpy as np

LOG = "checkpoint-log"


def log_dir(folder: Path) -> Path:
    """Where the row files of a checkpoint part in `folder` live: under the run's
    `checkpoint-log`, at the part's path below the checkpoint folder (`checkpoint`,
    `checkpoint-new`), so a checkpoint swap never moves them."""
    folder = Path(folder).resolve()
    for parent in (folder, *folder.parents):
        if parent.name.startswith("checkpoint"):
            return parent.parent / LOG / folder.relative_to(parent)
    return folder / LOG  # a folder outside any run's checkpoint: its own log


@dataclass
class RowLog:
    """A ring of rows as a checkpoint records it: the first `rows` rows of each field's file
    count, the ring stood at `pos` (`full`: it has wrapped), `written` rows were ever put in
    it, and the next save writes from `next_from` on (a row after it may still change: the
    rows of an episode not yet closed). `fields`: each field's dtype and row shape."""

    rows: int = 0
    pos: int = 0
    full: bool = False
    written: int = 0
    next_from: int = 0
    fields: dict[str, tuple[str, list[int]]] = field(default_factory=dict)

    def to_json(self) -> str:
        return json.dumps(asdict(self))

    @classmethod
    def from_json(cls, text: str) -> RowLog:
        return cls(**json.loads(text))


def _write(path: Path, arr: np.ndarray, a: int, b: int) -> None:
    if b <= a:
        return
    row = arr[0:1].nbytes
    with open(path, "r+b" if path.exists() else "w+b") as f:
        f.seek(a * row)
        f.write(np.ascontiguousarray(arr[a:b]).tobytes())


def write_rows(folder: Path, arrays: dict[str, np.ndarray], previous: RowLog | None, *,
               pos: int, full: bool, written: int, settled: int | None = None) -> RowLog:
    """Write what changed of a ring of rows (`arrays`, each with the rows on axis 0) since
    `previous` (None: everything): the rows from its `next_from` to `pos`, around the ring
    if it wrapped, everything if it went round whole. Rows from `settled` on (default
    `pos`) may still change: the next save writes them again. Returns the log the
    checkpoint keeps."""
    out = Path(log_dir(folder))
    out.mkdir(parents=True, exist_ok=True)
    size = len(next(iter(arrays.values())))
    n = size if full else pos
    fields = {k: (v.dtype.str, list(v.shape[1:])) for k, v in arrays.items()}
    start = None if previous is None or previous.fields != fields else previous.next_from
    if start is None or written - previous.written >= size:
        ranges = [(0, n)]
    elif pos >= start:
        ranges = [(start, pos)]
    else:  # the ring wrapped since: to its end, then from its start
        ranges = [(start, size), (0, pos)]
    for name, arr in arrays.items():
        for a, b in ranges:
            _write(out / f"{name}.bin", arr, a, b)
    return RowLog(rows=n, pos=pos, full=full, written=written,
                  next_from=pos if settled is None else settled, fields=fields)
def read_rows(folder: Path, log: RowLog) -> dict[str, np.ndarray]:
    """The first `log.rows` rows of every field `write_rows` wrote for `folder`."""
    src = Path(log_dir(folder))
    out = {}
    for name, (dtype, shape) in log.fields.items():
        dt = np.dtype(dtype)
        per = int(np.prod(shape)) if shape else 1
        if log.rows == 0:  # nothing was ever written (an option that never acted)
            out[name] = np.zeros((0, *shape), dt)
            continue
        data = np.fromfile(src / f"{name}.bin", dtype=dt, count=log.rows * per)
        if len(data) != log.rows * per:
            raise ValueError(f"{src / name}.bin: {len(data) // max(per, 1)} rows, the "
                             f"checkpoint counts {log.rows}")
        out[name] = data.reshape(log.rows, *shape)
    return out
