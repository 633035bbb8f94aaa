"""The house may be rebuilt; what it does may not change.

`tests/data/smoke_epochs.json` holds every trained method's stored epoch rows of a `smoke`
training with seed 0 on the committed suites, recorded on the code before issue 30's
reorganisation (through the CLI, the one interface that reorganisation does not move). Each
method is trained again here and its rows — success figures, PAES's schedule, the epoch's
`extra` counters — must be the same, to the last digit; only wall-clock columns are left out.
A change that is meant to change learning regenerates the file and says why in its commit:

    python tests/test_behaviour_kept.py --write
"""

from __future__ import annotations

import json
import sys
from pathlib import Path

import pytest

FIXTURE = Path(__file__).resolve().parent / "data" / "smoke_epochs.json"
ROOT = Path(__file__).resolve().parents[1]
METHODS = ("vgpa", "no-vg", "no-paes", "vgpa-demo", "vgpa-dagger", "vgpa-ibrl",
           "vgpa-dagger-ft", "hac", "flat")
UNTIMED = ("wall_time_s", "created_at", "name", "run_id")


def smoke_rows(method: str, tmp: Path) -> list[dict]:
    """The epoch rows of `vgpa train --method METHOD --preset smoke --seed 0`, untimed."""
    from typer.testing import CliRunner

    from vgpa_cli.cli.app import app
    from vgpa_cli.db.store import Store

    db = f"sqlite:///{tmp}/smoke.db"
    result = CliRunner().invoke(app, [
        "train", "--method", method, "--preset", "smoke", "--seed", "0",
        "--scenarios", str(ROOT / "scenarios" / "train"), "--db", db,
        "--runs-dir", str(tmp / "runs")])
    assert result.exit_code == 0, result.output
    rows = Store(db).epochs_frame([Store(db).list_runs()[-1].id]).to_dict(orient="records")
    return [{k: (_portable(json.loads(v)) if k == "extra" else v) for k, v in r.items()
             if k not in UNTIMED} for r in rows]


def _portable(extra: dict) -> dict:
    """The epoch's counters, the validation folder named relative to the checkout (CI's
    clean clone lives elsewhere)."""
    if isinstance(extra.get("val_source"), str):
        extra["val_source"] = extra["val_source"].replace(str(ROOT) + "/", "")
    return extra


@pytest.mark.parametrize("method", METHODS)
def test_a_smoke_training_stores_the_same_epoch_rows_as_before(method, tmp_path,
                                                              monkeypatch):
    monkeypatch.chdir(ROOT)  # the val split beside scenarios/train, as when recorded
    expected = json.loads(FIXTURE.read_text())[method]
    assert smoke_rows(method, tmp_path) == expected


if __name__ == "__main__" and sys.argv[1:] == ["--write"]:
    import os
    import tempfile

    os.chdir(ROOT)
    FIXTURE.write_text(json.dumps(
        {m: smoke_rows(m, Path(tempfile.mkdtemp())) for m in METHODS}, indent=1,
        default=str) + "\n")
    print(f"wrote {FIXTURE}")
