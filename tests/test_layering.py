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
