"""`python -m fmus.build [--out DIR] [--force] [NAME ...]`: build the FMUs, only what changed."""

from __future__ import annotations

import argparse
import sys
import tempfile
import zipfile
from pathlib import Path

from .bundle import source_hash, stage
from .catalogue import BY_NAME, FMUS, FmuSpec

DEFAULT_OUT = Path("build") / "fmus"


def built_hash(fmu: Path) -> str | None:
    try:
        with zipfile.ZipFile(fmu) as z:
            return z.read("resources/build_hash.txt").decode().strip()
    except (OSError, KeyError, zipfile.BadZipFile):
        return None


def build_one(spec: FmuSpec, out: Path, force: bool = False) -> tuple[Path, bool]:
    """Returns (path, rebuilt)."""
    from pythonfmu.builder import FmuBuilder

    fmu = out / f"{spec.model_name}.fmu"
    digest = source_hash(spec)
    if not force and fmu.exists() and built_hash(fmu) == digest:
        return fmu, False
    out.mkdir(parents=True, exist_ok=True)
    with tempfile.TemporaryDirectory(prefix="robotfmu_") as tmp:
        script, files = stage(spec, Path(tmp), digest)
        FmuBuilder.build_FMU(script, dest=fmu, project_files=files)
    return fmu, True


def build_all(out: Path = DEFAULT_OUT, names: list[str] | None = None, force: bool = False,
              verbose: bool = True) -> dict[str, Path]:
    specs = [BY_NAME[n] for n in names] if names else list(FMUS)
    paths = {}
    for spec in specs:
        path, rebuilt = build_one(spec, out, force)
        paths[spec.model_name] = path
        if verbose:
            print(f"{'built' if rebuilt else 'up to date'}: {path}")
    return paths


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(prog="python -m fmus.build", description=__doc__)
    p.add_argument("--out", type=Path, default=DEFAULT_OUT)
    p.add_argument("--force", action="store_true", help="rebuild even if up to date")
    p.add_argument("names", nargs="*", help=f"FMUs to build (default all: {', '.join(BY_NAME)})")
    args = p.parse_args(argv)
    unknown = [n for n in args.names if n not in BY_NAME]
    if unknown:
        print(f"error: unknown FMU {unknown[0]!r} (known: {', '.join(BY_NAME)})", file=sys.stderr)
        return 2
    build_all(args.out, args.names, args.force)
    return 0


if __name__ == "__main__":
    sys.exit(main())
