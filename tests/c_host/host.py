"""Helpers to run an FMU in the plain-C importer ``fmu_host.c`` (a non-Python host).

Why: pythonfmu FMUs embed CPython. Inside a Python importer (fmpy) they reuse the running
interpreter; in a C tool they must bring one up themselves. This module reproduces that situation
and sets up the environment the embedded interpreter needs:

* ``libpythonfmu-export.so`` (copied as ``binaries/linux64/<id>.so``) has undefined ``Py*`` symbols
  and does not link or dlopen libpython, so ``dlopen`` fails ("undefined symbol: _Py_NoneStruct")
  unless libpython is already global in the process. We use ``LD_PRELOAD=<libpython>``; linking the
  host with ``-lpython3.X -Wl,--no-as-needed`` (plus rpath) works too. A Python built without
  ``--enable-shared`` (no libpython .so) cannot host pythonfmu FMUs in a C tool at all.
* pythonfmu calls ``Py_SetProgramName("./PythonFMU")`` + ``Py_Initialize()``, so the prefix is
  guessed (compiled-in prefix / ``python3`` on PATH) and the venv is never seen: ``import numpy``
  would fail or pick the base interpreter's numpy. We set ``PYTHONHOME`` to the running
  interpreter's base prefix (stdlib) and ``PYTHONPATH`` to its ``sys.path`` (venv site-packages,
  .pth/editable-install entries).
"""

from __future__ import annotations

import os
import subprocess
import sys
import sysconfig
import tempfile
import zipfile
from pathlib import Path

HOST_SOURCE = Path(__file__).with_name("fmu_host.c")


def find_libpython() -> Path:
    """Locate the running interpreter's shared libpython (pythonfmu FMUs need it in C hosts)."""
    cfg = sysconfig.get_config_var
    version = f"{cfg('VERSION')}{getattr(sys, 'abiflags', '')}"
    names = [
        cfg("INSTSONAME"),
        cfg("LDLIBRARY"),
        f"libpython{version}.so.1.0",
        f"libpython{version}.so",
    ]
    libdir = cfg("LIBDIR") or ""
    dirs = [
        libdir,
        os.path.join(libdir, cfg("MULTIARCH") or ""),
        os.path.join(sys.base_prefix, "lib"),
    ]
    for d in dirs:
        for name in names:
            if name and name.endswith((".so", ".so.1.0")) and os.path.isfile(os.path.join(d, name)):
                return Path(d, name)
    raise RuntimeError(
        f"no shared libpython for {sys.executable} (Py_ENABLE_SHARED={cfg('Py_ENABLE_SHARED')}; "
        f"looked for {names} in {dirs}): pythonfmu FMUs cannot run in a non-Python host"
    )


def embedding_env(
    base: dict[str, str] | None = None, extra_pythonpath: list[str] | None = None
) -> dict[str, str]:
    """Environment for a non-Python host so pythonfmu's embedded interpreter matches this one.

    ``extra_pythonpath`` is prepended to PYTHONPATH. Needed e.g. for packages installed in
    editable mode by a setuptools import hook: such a hook is not a ``sys.path`` entry, and the
    embedded interpreter does not read the venv's .pth files.
    """
    env = dict(os.environ if base is None else base)
    preload = str(find_libpython())
    env["LD_PRELOAD"] = f"{preload} {env['LD_PRELOAD']}" if env.get("LD_PRELOAD") else preload
    home = sys.base_prefix
    if sys.base_exec_prefix != sys.base_prefix:
        home = f"{sys.base_prefix}{os.pathsep}{sys.base_exec_prefix}"
    env["PYTHONHOME"] = home
    paths = [*(extra_pythonpath or []), *(p for p in sys.path if p and os.path.isdir(p))]
    env["PYTHONPATH"] = os.pathsep.join(paths)
    return env


def compile_host(out_dir: str | os.PathLike[str]) -> Path:
    """Compile fmu_host.c with the system ``cc`` into ``out_dir`` and return the executable path."""
    exe = Path(out_dir) / "fmu_host"
    cmd = ["cc", "-std=c99", "-O2", "-Wall", "-Wextra", "-o", str(exe), str(HOST_SOURCE), "-ldl"]
    res = subprocess.run(cmd, capture_output=True, text=True, timeout=120)
    if res.returncode != 0:
        raise RuntimeError(f"compiling {HOST_SOURCE} failed:\n{res.stderr}")
    return exe


def run_c_host(
    fmu_path: str | os.PathLike[str],
    model_identifier: str,
    step: float,
    n: int,
    sets: dict[int, float],
    prints: list[int],
    workdir: str | os.PathLike[str] | None = None,
    timeout: float = 60.0,
    extra_pythonpath: list[str] | None = None,
    no_free: bool = False,
) -> list[list[float]]:
    """Run ``fmu_path`` for ``n`` steps of ``step`` in the C host; return one row per step.

    ``sets`` maps Real value reference -> value (set in initialisation mode), ``prints`` lists the
    Real value references to read after each ``fmi2DoStep``. Row k is ``[t_{k+1}, *values]`` with
    ``t_{k+1} = (k+1) * step`` (no row for t0). ``workdir`` (default: a fresh temp dir) receives the
    unzipped FMU and the compiled host; ``extra_pythonpath`` goes to :func:`embedding_env`.
    Raises RuntimeError with the host's stderr on a non-zero exit status.
    """
    res = run_c_host_process(fmu_path, model_identifier, step, n, sets, prints, workdir, timeout,
                             extra_pythonpath, no_free)
    if res.returncode != 0:
        raise RuntimeError(
            f"fmu_host exited with {res.returncode}\ncmd: {res.args}\nstderr:\n{res.stderr}"
        )
    return [[float(x) for x in line.split(",")] for line in res.stdout.splitlines() if line.strip()]


def run_c_host_process(
    fmu_path: str | os.PathLike[str],
    model_identifier: str,
    step: float,
    n: int,
    sets: dict[int, float],
    prints: list[int],
    workdir: str | os.PathLike[str] | None = None,
    timeout: float = 60.0,
    extra_pythonpath: list[str] | None = None,
    no_free: bool = False,
) -> subprocess.CompletedProcess[str]:
    """As :func:`run_c_host`, but returns the finished process whatever its exit status (for
    tests of failures: the host's stderr carries the FMU's log and its own last line)."""
    work = Path(workdir) if workdir is not None else Path(tempfile.mkdtemp(prefix="fmu_host_"))
    work.mkdir(parents=True, exist_ok=True)
    exe = work / "fmu_host"
    if not exe.exists() or exe.stat().st_mtime < HOST_SOURCE.stat().st_mtime:
        exe = compile_host(work)
    unzipped = work / f"{Path(fmu_path).stem}_unzipped"
    with zipfile.ZipFile(fmu_path) as z:
        z.extractall(unzipped)
    args = [str(exe), str(unzipped), model_identifier, repr(float(step)), str(int(n))]
    args += [f"{vr}={float(v)!r}" for vr, v in sets.items()]
    if prints:
        args += ["--print", ",".join(str(int(vr)) for vr in prints)]
    if no_free:  # end after fmi2Terminate, without fmi2FreeInstance (fmu_host.c)
        args.append("--no-free")
    env = embedding_env(extra_pythonpath=extra_pythonpath)
    return subprocess.run(args, capture_output=True, text=True, timeout=timeout, env=env)
