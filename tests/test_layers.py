"""The product boundary and the script/test rules, checked on the import graph (not by grep).

lapcam_nodes imports neither sim nor offline; offline never imports sim (contracts in
pyproject.toml, run with import-linter). Scripts use the installed package: no sys.path
edits, no private names; tests do not import scripts and scripts do not import tests.
"""
from __future__ import annotations

import ast
import shutil
import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
LINT = [sys.executable, "-c", "import sys; from importlinter.cli import lint_imports_command; sys.exit(lint_imports_command())"]


def _lint(cwd: Path) -> subprocess.CompletedProcess:
    return subprocess.run(LINT + ["--config", str(cwd / "pyproject.toml"), "--no-cache"], cwd=cwd,
                          env={"PYTHONPATH": str(cwd), "PATH": "/usr/bin:/bin"},
                          capture_output=True, text=True, timeout=120)


@pytest.mark.timeout(180)
def test_layer_contracts_hold_on_this_checkout():
    res = _lint(ROOT)
    assert res.returncode == 0, res.stdout + res.stderr
    assert "2 kept, 0 broken" in res.stdout


@pytest.mark.timeout(180)
@pytest.mark.parametrize("module, line", [
    ("lapcam_nodes/core/_layer_probe.py", "from sim.world import SimWorld\n"),
    ("lapcam_nodes/_layer_probe.py", "def f():\n    import offline.events  # a lazy import counts too\n"),
    ("offline/_layer_probe.py", "import sim.scenario\n"),
])
def test_a_forbidden_import_breaks_the_contracts(tmp_path, module, line):
    for pkg in ("lapcam_nodes", "offline", "sim"):
        shutil.copytree(ROOT / pkg, tmp_path / pkg, ignore=shutil.ignore_patterns("__pycache__", "*.npy", "*.pt"))
    shutil.copy(ROOT / "pyproject.toml", tmp_path / "pyproject.toml")
    assert _lint(tmp_path).returncode == 0
    (tmp_path / module).write_text(line)
    res = _lint(tmp_path)
    assert res.returncode != 0 and "BROKEN" in res.stdout, res.stdout + res.stderr


def _imports(path: Path) -> list[tuple[str, list[str]]]:
    out = []
    for node in ast.walk(ast.parse(path.read_text(), str(path))):
        if isinstance(node, ast.Import):
            out += [(a.name, []) for a in node.names]
        elif isinstance(node, ast.ImportFrom) and node.level == 0 and node.module:
            out.append((node.module, [a.name for a in node.names]))
    return out


def test_scripts_and_tests_keep_to_themselves():
    scripts = {p.stem for p in (ROOT / "scripts").glob("*.py")}
    test_modules = {p.stem for p in (ROOT / "tests").glob("*.py")}
    ours = ("lapcam_nodes", "offline", "sim")
    problems = []
    for path in sorted((ROOT / "scripts").glob("*.py")):
        text = path.read_text()
        if "sys.path" in text:
            problems.append(f"{path.name}: edits sys.path (import the installed package)")
        for module, names in _imports(path):
            top = module.split(".")[0]
            if top in test_modules or top == "tests":
                problems.append(f"{path.name}: imports the test module {module}")
            if top in ours:
                problems += [f"{path.name}: imports the private name {module}.{n}" for n in names
                             if n.startswith("_")]
    for path in sorted((ROOT / "tests").glob("*.py")):
        for module, _ in _imports(path):
            if module.split(".")[0] in scripts | {"scripts"}:
                problems.append(f"tests/{path.name}: imports the script {module}")
    assert not problems, "\n".join(problems)
