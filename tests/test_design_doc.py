"""Issue 37: a repository that carries its own design.

The design is `docs/design.md`; the README, the docs and every code comment and docstring cite
`docs/` only — nothing outside the repository (the old `../shared/DESIGN.md` is not in a
clone) — and every section they cite exists.
"""

from __future__ import annotations

import re
from pathlib import Path

REPO = Path(__file__).resolve().parents[1]
DESIGN = REPO / "docs" / "design.md"
OUTSIDE = re.compile(r"DESIGN|\.\./shared|shared/DESIGN|shared/paper")
CITED = re.compile(r"design\.md\)?\s*§\s*(\d+)")
HISTORY = REPO / "docs" / "history.md"
"""What earlier issues measured, as it was written then (it quotes the design of its day)."""
LEFT_FOR_THE_LEAD: set[str] = set()
"""Files whose outside citations were being edited by another session when the rest moved to
`docs/design.md`: each still has one, and leaves this set when it is fixed."""


def sources() -> list[Path]:
    files = [REPO / "README.md", REPO / "pyproject.toml", REPO / "Makefile"]
    for folder, pattern in (("vgpa_cli", "*.py"), ("benchmarks", "*.py"), ("tests", "*.py"),
                            ("docs", "*.md"), ("configs", "*.toml"),
                            ("vgpa_cli/data", "*.toml")):
        files += sorted((REPO / folder).rglob(pattern))
    return [f for f in files if f not in (HISTORY, Path(__file__).resolve())]


def sections() -> set[int]:
    return {int(n) for n in re.findall(r"^## (\d+)\. ", DESIGN.read_text(), flags=re.M)}


def test_the_design_has_its_sections():
    assert sections() == set(range(1, 10))
    text = DESIGN.read_text()
    for topic in ("The world", "Scenarios, splits and the guard", "Perception",
                  "The agent and the methods", "Measuring", "The results database", "Layout"):
        assert re.search(rf"^## \d+\. {topic}", text, flags=re.M), topic


def test_nothing_cites_a_document_outside_the_repository():
    found = {}
    for f in sources():
        rel = f.relative_to(REPO).as_posix()
        hits = [n for n, line in enumerate(f.read_text(encoding="utf-8").splitlines(), 1)
                if OUTSIDE.search(line)]
        if hits:
            found[rel] = hits
    assert set(found) <= LEFT_FOR_THE_LEAD, {k: v for k, v in found.items()
                                             if k not in LEFT_FOR_THE_LEAD}
    fixed = LEFT_FOR_THE_LEAD - set(found)
    assert not fixed, f"fixed, so take them out of LEFT_FOR_THE_LEAD: {sorted(fixed)}"


def test_every_cited_section_exists():
    have = sections()
    bad = []
    for f in sources() + [HISTORY]:
        for n, line in enumerate(f.read_text(encoding="utf-8").splitlines(), 1):
            bad += [f"{f.relative_to(REPO)}:{n}: §{s}" for s in CITED.findall(line)
                    if int(s) not in have]
    assert not bad, bad
    cited = sum(len(CITED.findall(f.read_text(encoding="utf-8"))) for f in sources())
    assert cited >= 25  # the code does cite it


def test_the_readme_points_at_the_design():
    assert "(docs/design.md)" in (REPO / "README.md").read_text()
