"""`python -m fmus.build [--fmi 2|3] [--out DIR] [--force] [NAME ...]`: build the FMUs (FMI 2.0
with pythonfmu into build/fmus/, FMI 3.0 with pythonfmu3 into build/fmus3/), only what changed."""

from __future__ import annotations

import argparse
import dataclasses
import json
import os
import subprocess
import sys
import tempfile
import zipfile
from pathlib import Path

from .bundle import ROOT, package_dir, source_hash, stage
from .catalogue import BY_NAME, FMUS, FmuSpec
from .reference import write_reference


def block_class(spec: FmuSpec) -> type:
    """The block class of this project (not the bundled copy) for an FMU spec."""
    import importlib

    return getattr(importlib.import_module(spec.module), spec.class_name)

DEFAULT_OUT = Path("build") / "fmus"


def built_hash(fmu: Path) -> str | None:
    try:
        with zipfile.ZipFile(fmu) as z:
            return z.read("resources/build_hash.txt").decode().strip()
    except (OSError, KeyError, zipfile.BadZipFile):
        return None


def is_up_to_date(spec: FmuSpec, out: Path) -> bool:
    fmu = out / f"{spec.model_name}.fmu"
    return fmu.exists() and built_hash(fmu) == source_hash(spec)


def build_one(spec: FmuSpec, out: Path) -> Path:
    """Build one FMU in this process (a fresh one: see build_all)."""
    from pythonfmu.builder import FmuBuilder

    fmu = out / f"{spec.model_name}.fmu"
    out.mkdir(parents=True, exist_ok=True)
    with tempfile.TemporaryDirectory(prefix="robotfmu_") as tmp:
        script, files = stage(spec, Path(tmp) / "src", source_hash(spec))
        docs = Path(tmp) / "documentation"
        write_reference(block_class(spec), spec.model_name, docs)
        FmuBuilder.build_FMU(script, dest=fmu, project_files=files, documentation_folder=docs)
    return fmu


def build_all(out: Path = DEFAULT_OUT, names: list[str] | None = None, force: bool = False,
              verbose: bool = True, fmi: int = 2) -> dict[str, Path]:
    """Build what changed, in a subprocess: pythonfmu's builder imports the entry scripts
    and, in a process that already runs FMUs, would find an FMU's bundled copy of
    pythonfmu (without binaries) first on sys.path. `fmi=3`: the FMI 3.0 FMUs
    (fmus/fmi3/build3.py)."""
    if fmi == 3:
        from .fmi3.build3 import build_all3

        return build_all3(out, names, force, verbose)
    specs = [BY_NAME[n] for n in names] if names else list(FMUS)
    stale = [s.model_name for s in specs if force or not is_up_to_date(s, out)]
    if stale:
        # The specs travel along: a TTC registered at run time is unknown to a fresh
        # catalogue (fmus.catalogue.register_ttc); its package's folder joins the path.
        todo = [BY_NAME[n] for n in stale]
        paths = dict.fromkeys(str(package_dir(s.module.split(".")[0]).parent) for s in todo)
        env = {**os.environ, "PYTHONPATH": os.pathsep.join(
            [*paths, *filter(None, [os.environ.get("PYTHONPATH")])])}
        cmd = [sys.executable, "-m", "fmus.build", "--out", str(out.resolve()), "--in-process",
               "--specs", json.dumps([dataclasses.asdict(s) for s in todo])]
        res = subprocess.run(cmd, capture_output=True, text=True, cwd=ROOT, env=env)
        if res.returncode != 0:
            raise RuntimeError(f"building {', '.join(stale)} failed:\n{res.stderr.strip()}")
    if verbose:
        for spec in specs:
            state = "built" if spec.model_name in stale else "up to date"
            print(f"{state}: {out / (spec.model_name + '.fmu')}")
    return {s.model_name: out / f"{s.model_name}.fmu" for s in specs}


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(prog="python -m fmus.build", description=__doc__)
    p.add_argument("--fmi", type=int, choices=(2, 3), default=2,
                   help="FMI version: 2 (pythonfmu, default) or 3 (pythonfmu3)")
    p.add_argument("--out", type=Path, default=None,
                   help="default build/fmus (FMI 2.0), build/fmus3 (FMI 3.0)")
    p.add_argument("--force", action="store_true", help="rebuild even if up to date")
    p.add_argument("--in-process", action="store_true", help=argparse.SUPPRESS)
    p.add_argument("--specs", default=None, help=argparse.SUPPRESS)  # JSON, with --in-process
    p.add_argument("names", nargs="*", help=f"FMUs to build (default all: {', '.join(BY_NAME)})")
    args = p.parse_args(argv)
    unknown = [n for n in args.names if n not in BY_NAME]
    if unknown:
        print(f"error: unknown FMU {unknown[0]!r} (known: {', '.join(BY_NAME)})", file=sys.stderr)
        return 2
    if args.in_process:  # the worker of build_all: a fresh interpreter
        todo = ([FmuSpec(**d) for d in json.loads(args.specs)] if args.specs else
                [BY_NAME[name] for name in args.names or list(BY_NAME)])
        builder = build_one
        if args.fmi == 3:
            from .fmi3.build3 import build_one3 as builder
        for spec in todo:
            builder(spec, args.out)
        return 0
    if args.out is None:
        args.out = DEFAULT_OUT if args.fmi == 2 else Path("build") / "fmus3"
    build_all(args.out, args.names, args.force, fmi=args.fmi)
    return 0


if __name__ == "__main__":
    sys.exit(main())
