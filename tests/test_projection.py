"""Issue 37: the projection is bounded (`benchmarks/projection.py`): a logistic in log env
steps, fitted by binomial quasi-likelihood, whose interval cannot pass 100 %; and the ladder
topic quotes what the script reports from the committed record."""

from __future__ import annotations

import importlib.util
import os
import re
import shutil
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

REPO = Path(__file__).resolve().parents[1]


@pytest.fixture(scope="module")
def projection():
    spec = importlib.util.spec_from_file_location("projection_bench",
                                                  REPO / "benchmarks" / "projection.py")
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


def test_the_fit_recovers_a_known_logistic(projection):
    x = np.linspace(4.0, 6.0, 40)
    a, b = projection.fit(x, projection.sigmoid(-9.0 + 1.7 * x))
    assert a[0] == pytest.approx(-9.0, abs=1e-6) and b[0] == pytest.approx(1.7, abs=1e-6)
    rows = np.stack([projection.sigmoid(2.0 - 0.5 * x), projection.sigmoid(-3.0 + 0.8 * x)])
    a, b = projection.fit(np.stack([x, x]), rows)  # many fits at once, each its own
    assert a == pytest.approx([2.0, -3.0], abs=1e-6) and b == pytest.approx([-0.5, 0.8], abs=1e-6)


def test_an_interval_near_the_ceiling_stays_below_it(projection):
    """Shares rising towards 1: a straight line's interval would pass 100 %."""
    rng = np.random.default_rng(1)
    x = np.linspace(4.0, 5.5, 200)
    y = np.clip(projection.sigmoid(-20 + 4.5 * x) + rng.normal(0, 0.05, x.size), 0, 1)
    lo, hi = projection.block_bootstrap(x, y, 6.5, block=10, n=300)
    line = np.polyval(np.polyfit(x, y, 1), 6.5)
    assert line > 1.0  # what the old fit would have said
    assert 0.0 < lo <= hi < 1.0


def test_the_ladder_topic_quotes_the_report_from_the_record(tmp_path):
    record = tmp_path / "record.db"
    shutil.copy(REPO / "results" / "vgpa-results.db", record)
    p = subprocess.run([sys.executable, str(REPO / "benchmarks" / "projection.py"), "--db",
                        f"sqlite:///{record}", "--out", str(tmp_path)], cwd=tmp_path,
                       capture_output=True, text=True, timeout=300,
                       env={**os.environ, "PYTHONPATH": str(REPO)})
    assert p.returncode == 0, p.stderr
    report = (tmp_path / "projection.md").read_text()
    intervals = [tuple(map(float, m)) for m in re.findall(r"\[(-?[\d.]+), (-?[\d.]+)\]", report)]
    assert len(intervals) == 10 and all(0.0 <= lo <= hi <= 100.0 for lo, hi in intervals)
    rows = {}
    for line in report.splitlines():
        cells = [c.strip() for c in line.strip("|").split("|")]
        if len(cells) == 10 and cells[9].startswith("["):
            run = "1x" if cells[0].endswith("20261220T130703") else "4x"
            rows[(run, cells[1].replace("> ", ""), cells[2])] = (cells[8], cells[9])
    topic = (REPO / "docs" / "decisions" / "ladder.md").read_text()
    quoted = re.findall(r"^\| `vgpa` (\dx) \| epochs > (\d+) \| ([\d.]+) % \| (\[[^]]+\]) \| "
                        r"([\d.]+) % \| (\[[^]]+\]) \|$", topic, flags=re.M)
    assert len(quoted) == 5
    for run, skip, harvest, h_ci, push, p_ci in quoted:
        assert rows[(run, skip, "harvest")] == (harvest, h_ci)
        assert rows[(run, skip, "push")] == (push, p_ci)
    two_point = re.search(r"it reads \*\*([\d.]+) %\*\*", report).group(1)
    assert f"reads {two_point} % at 30,000 episodes" in " ".join(topic.split())
