"""controllers/ and plant/ import only the standard library, numpy and scipy, and reach
each other's or the project's modules only by relative imports within their package."""

from __future__ import annotations

import ast
import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
PACKAGES = ("controllers", "plant")
THIRD_PARTY_OK = {"numpy", "scipy"}
# tomli is the PyPI backport of the standard library's tomllib (Python 3.10 only); it is
# accepted only as the fallback of a `try: import tomllib` block.
BACKPORTS = {"tomli": "tomllib"}
PROJECT = {"controllers", "plant", "fmus", "testbench", "tests"}
FORBIDDEN = {"fmpy", "pythonfmu", "control", "matplotlib", "libcosimpy", "simpful"}


def _sources() -> list[Path]:
    files = sorted(p for pkg in PACKAGES for p in (ROOT / pkg).glob("*.py"))
    assert len(files) >= 10
    return files


def _stdlib(name: str) -> bool:
    return name in sys.stdlib_module_names or name == "__future__"


def _backport_ok(tree: ast.AST, node: ast.Import) -> bool:
    """node imports a backport inside the handler of a try that imports the original."""
    names = {a.name for a in node.names}
    for t in ast.walk(tree):
        if isinstance(t, ast.Try) and any(node in ast.walk(h) for h in t.handlers):
            tried = {a.name for s in t.body if isinstance(s, ast.Import) for a in s.names}
            if all(BACKPORTS.get(n) in tried for n in names):
                return True
    return False


def _violations(path: Path) -> list[str]:
    tree = ast.parse(path.read_text(), filename=str(path))
    bad = []
    for node in ast.walk(tree):
        if isinstance(node, ast.Import):
            for alias in node.names:
                top = alias.name.split(".")[0]
                if top in BACKPORTS and _backport_ok(tree, node):
                    continue
                if not (_stdlib(top) or top in THIRD_PARTY_OK):
                    bad.append(f"line {node.lineno}: import {alias.name}")
        elif isinstance(node, ast.ImportFrom):
            if node.level == 0:
                top = (node.module or "").split(".")[0]
                if not (_stdlib(top) or top in THIRD_PARTY_OK):
                    bad.append(f"line {node.lineno}: from {node.module} import ...")
            elif node.level > 1:
                bad.append(f"line {node.lineno}: relative import leaves the package")
        elif isinstance(node, ast.Call):
            fn = node.func
            name = fn.id if isinstance(fn, ast.Name) else getattr(fn, "attr", "")
            if name in ("__import__", "import_module"):
                bad.append(f"line {node.lineno}: dynamic import")
    return bad


@pytest.mark.parametrize("path", _sources(), ids=lambda p: f"{p.parent.name}/{p.name}")
def test_imports_are_stdlib_numpy_scipy_or_relative(path):
    assert _violations(path) == []


def test_the_checker_catches_violations(tmp_path):
    """The checker itself can fail: each of these lines is refused."""
    for line in ("import controllers", "from plant import DiffDrive", "import fmpy",
                 "from pythonfmu import Fmi2Slave", "import control as ct",
                 "import matplotlib.pyplot as plt", "from testbench.scenarios.loader import x",
                 "from fmus import adapter", "from .. import plant", "import tomli",
                 "importlib.import_module('fmpy')"):
        p = tmp_path / "m.py"
        p.write_text(line + "\n")
        assert _violations(p), line
    p = tmp_path / "ok.py"
    p.write_text("import math\nimport numpy as np\nfrom scipy.interpolate import CubicSpline\n"
                 "from ._params import param\ntry:\n    import tomllib\n"
                 "except ModuleNotFoundError:\n    import tomli as tomllib\n")
    assert _violations(p) == []


def test_plant_params_is_the_controllers_file():
    # plant/_params.py is a link to controllers/_params.py, so the two never import each other
    a, b = ROOT / "plant" / "_params.py", ROOT / "controllers" / "_params.py"
    assert a.read_bytes() == b.read_bytes()


def test_importing_the_blocks_pulls_in_nothing_else():
    code = ("import sys, controllers, plant\n"
            "mods = {m.split('.')[0] for m in sys.modules}\n"
            f"print(sorted(mods & set({sorted(FORBIDDEN | (PROJECT - set(PACKAGES)))!r})))\n")
    p = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True,
                       cwd=ROOT, timeout=120)
    assert p.returncode == 0, p.stderr
    assert p.stdout.strip() == "[]"


# ---- testbench/: subpackages by job, imports one way (testbench/__init__.py) -------------

TESTBENCH = ROOT / "testbench"
# Which project packages and testbench subpackages each subpackage may import. The
# co-simulation engine knows nothing of the paper; reports sit on top of everything.
MAY_IMPORT = {
    "cosim": set(),
    "scenarios": set(),
    "parallel": set(),
    "loop": {"cosim", "scenarios", "controllers", "plant", "fmus"},
    "experiments": {"cosim", "scenarios", "loop", "parallel", "fmus"},
    "analysis": {"cosim", "scenarios", "loop", "experiments", "fmus"},
    "report": {"cosim", "scenarios", "loop", "experiments", "analysis"},
    "sweep": {"cosim", "scenarios", "loop", "experiments", "parallel", "report", "fmus"},
    "export": {"cosim", "scenarios", "loop", "fmus"},
    "study": {"cosim", "scenarios", "loop", "experiments", "parallel", "report", "sweep",
              "fmus"},
}
TOP_LEVEL_ENTRIES = {"__init__.py", "run.py", "stability.py", "bench.py"}


def _project_imports(path: Path) -> set[str]:
    """The project packages and testbench subpackages a module of testbench/SUB imports."""
    sub = path.relative_to(TESTBENCH).parts[0]
    tree = ast.parse(path.read_text(), filename=str(path))
    found = set()
    for node in ast.walk(tree):
        if isinstance(node, ast.Import):
            names = [a.name for a in node.names]
        elif isinstance(node, ast.ImportFrom) and node.level == 0:
            names = [node.module or ""]
        elif isinstance(node, ast.ImportFrom):
            parts = (node.module or "").split(".")
            if node.level == 1:
                continue  # within its own subpackage
            names = ["testbench." + parts[0]] if node.level == 2 else ["testbench.?"]
        else:
            continue
        for name in names:
            top, _, rest = name.partition(".")
            if top == "testbench":
                target = rest.split(".")[0]
                if target != sub:
                    found.add(target)
            elif top in PROJECT:
                found.add(top)
    return found


def _subpackage_modules() -> list[Path]:
    return sorted(p for p in TESTBENCH.rglob("*.py") if p.parent != TESTBENCH)


@pytest.mark.parametrize("path", _subpackage_modules(),
                         ids=lambda p: str(p.relative_to(TESTBENCH)))
def test_testbench_subpackages_import_one_way(path):
    sub = path.relative_to(TESTBENCH).parts[0]
    assert sub in MAY_IMPORT, f"new subpackage {sub}: declare what it may import"
    assert _project_imports(path) <= MAY_IMPORT[sub]


def test_the_one_way_rule_has_no_cycle():
    seen: dict[str, int] = {}

    def depth(sub: str, stack: tuple[str, ...] = ()) -> int:
        assert sub not in stack, f"cycle {stack + (sub,)}"
        deps = MAY_IMPORT.get(sub, set()) & set(MAY_IMPORT)
        seen[sub] = 1 + max((depth(d, stack + (sub,)) for d in deps), default=0)
        return seen[sub]

    for sub in MAY_IMPORT:
        depth(sub)
    assert seen["cosim"] == 1 and seen["report"] > seen["experiments"] > seen["loop"]


def test_the_subpackage_checker_catches_an_upward_import(tmp_path, monkeypatch):
    fake = tmp_path / "testbench"
    (fake / "cosim").mkdir(parents=True)
    monkeypatch.setattr(sys.modules[__name__], "TESTBENCH", fake)
    for line, expected in (("from ..scenarios.loader import Scenario", {"scenarios"}),
                           ("from testbench.report import table3", {"report"}),
                           ("import controllers.pi_ttc", {"controllers"}),
                           ("from .master import FmpyMaster", set())):
        p = fake / "cosim" / "m.py"
        p.write_text(line + "\n")
        assert _project_imports(p) == expected, line


def test_top_level_of_testbench_holds_only_the_commands():
    assert {p.name for p in TESTBENCH.glob("*.py")} <= TOP_LEVEL_ENTRIES


@pytest.mark.parametrize("folder", sorted({p.parent for p in ROOT.glob("*/**/*.py")
                                           if ".venv" not in p.parts and "build" not in p.parts}),
                         ids=lambda p: str(p.relative_to(ROOT)))
def test_no_folder_holds_more_than_eight_modules(folder):
    # public modules: a private helper (_params.py) and the entry points do not count
    modules = [p for p in folder.glob("*.py") if not p.name.startswith("_")]
    if folder.name == "tests":
        pytest.skip("test files are one per subject")
    assert len(modules) <= 8, sorted(p.name for p in modules)


MAX_FUNCTION_LINES = 80


def _long_functions(path: Path) -> list[str]:
    tree = ast.parse(path.read_text(), filename=str(path))
    return [f"{n.name} ({n.end_lineno - n.lineno + 1} lines)" for n in ast.walk(tree)
            if isinstance(n, (ast.FunctionDef, ast.AsyncFunctionDef))
            and n.end_lineno - n.lineno + 1 > MAX_FUNCTION_LINES]


@pytest.mark.parametrize("path", sorted(p for pkg in ("controllers", "plant", "fmus", "testbench")
                                        for p in (ROOT / pkg).rglob("*.py")),
                         ids=lambda p: str(p.relative_to(ROOT)))
def test_no_function_is_longer_than_80_lines(path):
    assert _long_functions(path) == []


def test_the_length_checker_counts_from_def_to_the_last_line(tmp_path):
    p = tmp_path / "m.py"
    p.write_text("def f():\n" + "    x = 1\n" * 79 + "\n\ndef g():\n" + "    x = 1\n" * 80)
    assert _long_functions(p) == ["g (81 lines)"]
