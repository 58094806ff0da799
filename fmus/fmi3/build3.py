"""`python -m fmus.build --fmi 3`: the FMI 3.0 FMUs (pythonfmu3) into build/fmus3/, only
what changed; fmus/build.py's command line calls these."""

from __future__ import annotations

import dataclasses
import json
import os
import subprocess
import sys
import tempfile
import zipfile
from pathlib import Path

from ..bundle import ROOT, package_dir
from ..catalogue import BY_NAME, FMUS, FmuSpec
from ..reference import write_reference
from .bundle3 import source_hash3, stage3

DEFAULT_OUT3 = Path("build") / "fmus3"


def _built_hash(fmu: Path) -> str | None:
    try:
        with zipfile.ZipFile(fmu) as z:
            return z.read("resources/build_hash.txt").decode().strip()
    except (OSError, KeyError, zipfile.BadZipFile):
        return None


def is_up_to_date3(spec: FmuSpec, out: Path) -> bool:
    fmu = out / f"{spec.model_name}.fmu"
    return fmu.exists() and _built_hash(fmu) == source_hash3(spec)


def _without_sources(fmu: Path) -> None:
    """pythonfmu3 ships its C++ wrapper in sources/ without the buildDescription.xml that
    FMI 3.0 asks of an FMU with sources; compiled alone they make no FMU (they embed
    Python), so they are dropped."""
    with zipfile.ZipFile(fmu) as z:
        items = [(i, z.read(i)) for i in z.infolist() if not i.filename.startswith("sources/")]
    with zipfile.ZipFile(fmu, "w", zipfile.ZIP_DEFLATED) as z:
        for info, data in items:
            z.writestr(info, data)


def build_one3(spec: FmuSpec, out: Path) -> Path:
    """Build one FMI 3.0 FMU in this process (a fresh one: see build_all3)."""
    from pythonfmu3.builder import FmuBuilder

    from ..build import block_class

    fmu = out / f"{spec.model_name}.fmu"
    out.mkdir(parents=True, exist_ok=True)
    with tempfile.TemporaryDirectory(prefix="robotfmu3_") as tmp:
        script, files = stage3(spec, Path(tmp) / "src", source_hash3(spec))
        docs = Path(tmp) / "documentation"
        write_reference(block_class(spec), spec.model_name, docs)
        built = FmuBuilder.build_FMU(script, dest=Path(tmp) / "out", project_files=files,
                                     documentation_folder=docs)
        _without_sources(built)
        os.replace(built, fmu)
    return fmu


def build_all3(out: Path = DEFAULT_OUT3, names: list[str] | None = None, force: bool = False,
               verbose: bool = True) -> dict[str, Path]:
    """Build what changed, in a fresh interpreter (as fmus.build.build_all does)."""
    specs = [BY_NAME[n] for n in names] if names else list(FMUS)
    stale = [s for s in specs if force or not is_up_to_date3(s, out)]
    if stale:
        paths = dict.fromkeys(str(package_dir(s.module.split(".")[0]).parent) for s in stale)
        env = {**os.environ, "PYTHONPATH": os.pathsep.join(
            [*paths, *filter(None, [os.environ.get("PYTHONPATH")])])}
        cmd = [sys.executable, "-m", "fmus.build", "--fmi", "3", "--out", str(out.resolve()),
               "--in-process", "--specs", json.dumps([dataclasses.asdict(s) for s in stale])]
        res = subprocess.run(cmd, capture_output=True, text=True, cwd=ROOT, env=env)
        if res.returncode != 0:
            raise RuntimeError(f"building {', '.join(s.model_name for s in stale)} (FMI 3.0) "
                               f"failed:\n{res.stderr.strip()}")
    if verbose:
        for spec in specs:
            state = "built" if spec in stale else "up to date"
            print(f"{state}: {out / (spec.model_name + '.fmu')}")
    return {s.model_name: out / f"{s.model_name}.fmu" for s in specs}
