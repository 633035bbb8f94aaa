"""The house's rules, checked on the code as it is (issue 30): import-linter's contracts hold
(`.importlinter`: the layers, one folder per method, what a robot's policy and runtime may
import, who may import the teachers), no two modules import each other — directly or around a
loop — in the import graph grimp builds, no module is over 450 lines, and every folder says
in its `__init__` what lives there and what it may import."""

from __future__ import annotations

import ast
import shutil
import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
PACKAGE = ROOT / "vgpa_cli"
MAX_LINES = 450


def test_the_import_contracts_hold():
    exe = Path(sys.executable).with_name("lint-imports")
    exe = str(exe) if exe.exists() else shutil.which("lint-imports")
    if exe is None:
        pytest.skip("import-linter is not installed (pip install -e '.[test]')")
    done = subprocess.run([exe, "--config", str(ROOT / ".importlinter")], cwd=ROOT,
                          capture_output=True, text=True, timeout=300)
    assert done.returncode == 0, done.stdout[-3000:]
    text = (ROOT / ".importlinter").read_text()
    for rule in ("vgpa_cli.policy", "stable_baselines3", "pybullet", "vgpa_cli.teachers",
                 "vgpa_cli.policy.onnx_runtime", "type = layers"):
        assert rule in text, rule


def test_no_module_imports_another_that_imports_it_back():
    """Strongly connected components of the package's import graph (every import, at the top
    or in a function): each must be a single module."""
    grimp = pytest.importorskip("grimp")
    graph = grimp.build_graph("vgpa_cli")
    mods = sorted(m for m in graph.modules if m.startswith("vgpa_cli"))
    edges = {m: {i for i in graph.find_modules_directly_imported_by(m)
                 if i.startswith("vgpa_cli") and i != m} for m in mods}
    index: dict[str, int] = {}
    low: dict[str, int] = {}
    stack: list[str] = []
    on: set[str] = set()
    loops: list[list[str]] = []

    def visit(v: str) -> None:  # Tarjan, iterative enough for a package of ~200 modules
        index[v] = low[v] = len(index)
        stack.append(v)
        on.add(v)
        for w in edges[v]:
            if w not in index:
                visit(w)
                low[v] = min(low[v], low[w])
            elif w in on:
                low[v] = min(low[v], index[w])
        if low[v] == index[v]:
            comp = []
            while True:
                w = stack.pop()
                on.discard(w)
                comp.append(w)
                if w == v:
                    break
            if len(comp) > 1:
                loops.append(sorted(comp))

    for m in mods:
        if m not in index:
            visit(m)
    assert loops == [], loops


def test_no_module_is_longer_than_a_newcomer_can_hold():
    long = {p.relative_to(ROOT).as_posix(): n for p in PACKAGE.rglob("*.py")
            if (n := len(p.read_text().splitlines())) > MAX_LINES}
    assert long == {}, long


def test_every_folder_says_what_lives_there_and_what_it_may_import():
    for init in PACKAGE.rglob("__init__.py"):
        doc = ast.get_docstring(ast.parse(init.read_text()))
        where = init.relative_to(ROOT).as_posix()
        assert doc, f"{where} has no docstring"
        assert "import" in doc.lower(), f"{where} does not say what it may import"
        assert len(doc.split(". ")) <= 4 and len(doc) <= 400, where


def test_a_robots_runtime_imports_with_every_learning_framework_blocked():
    """The ONNX runtime and the policy contract load in a process where torch, JAX,
    Gymnasium, PyBullet and stable-baselines3 cannot be imported at all: what a robot
    controller runs needs none of them (importing `vgpa_cli` itself imports nothing but its
    version)."""
    code = "\n".join([
        "import importlib.abc, sys",
        "BLOCKED = ('torch', 'jax', 'jaxlib', 'gymnasium', 'pybullet', 'stable_baselines3')",
        "class Block(importlib.abc.MetaPathFinder):",
        "    def find_spec(self, name, path, target=None):",
        "        if name.split('.')[0] in BLOCKED:",
        "            raise ImportError(f'blocked: {name}')",
        "sys.meta_path.insert(0, Block())",
        "import vgpa_cli.policy.onnx_runtime as rt",
        "import vgpa_cli.policy.controller, vgpa_cli.policy.observation",
        "assert not [m for m in sys.modules if m.split('.')[0] in BLOCKED]",
        "print('loaded', rt.OnnxPolicy.__name__, rt.OnnxController.__name__)",
    ])
    run = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True,
                         cwd=Path(__file__).resolve().parents[1], timeout=120)
    assert run.returncode == 0, run.stderr[-2000:]
    assert "loaded OnnxPolicy OnnxController" in run.stdout
