"""Let a process that has loaded pythonfmu FMUs exit without corrupting its heap.

pythonfmu 0.7.0's binary keeps its interpreter helper in a global
``std::shared_ptr<PyState>`` and also resets it from an ELF destructor
(``onLibraryUnload`` -> ``finalizePythonInterpreter``). On a dlclose that really unloads
the library the order is fine. At process exit it is not: ``exit()`` first runs the
shared_ptr's C++ destructor, which frees the control block, then ``_dl_fini`` runs the
ELF destructor, which decrements the use count inside the freed block. The write lands on
glibc's free-list links and the process aborts in a later ``free`` ("corrupted
double-linked list", exit 134), at random (1 in 10 to 30 runs here), after all its
results are written. valgrind names it: "Invalid read ... in finalizePythonInterpreter
... inside a block of size 128 free'd". The first pythonfmu library of a process is
never unloaded (its STB_GNU_UNIQUE symbols pin it), so dlclose does not avoid it.

The cure is to call the exported ``finalizePythonInterpreter`` while Python is still
running: it empties the global while its control block is alive, and both exit-time
destructors then find it empty. Instances still alive keep their own reference to the
PyState. Our importers call `guard_loaded` once their FMUs are loaded (fmpy, libcosim):
it takes a handle to every FMU library mapped at that moment, which keeps it mapped so
that the call at exit is valid, and makes the call for each at interpreter exit. This
covers pythonfmu FMUs that are not ours; our own FMUs guard themselves in any Python host
(``fmus/adapter.py``, ``guard_pythonfmu_exit``).
"""

from __future__ import annotations

import _ctypes
import atexit
import ctypes
import os
import sys
from typing import Any

RELEASE_SYMBOL = "finalizePythonInterpreter"
_HELD: dict[str, Any] = {}  # library path -> its finalizePythonInterpreter
_NOT_PYTHONFMU: set[str] = set()  # FMU libraries from other exporters, not asked again
_REGISTERED: list[bool] = []


def loaded_fmu_libraries() -> list[str]:
    """Paths of the shared libraries mapped into this process from an FMU's binaries/."""
    try:
        with open("/proc/self/maps") as maps:
            fields = [line.split(None, 5) for line in maps]  # address perms ... pathname
    except OSError:
        return []
    paths = {f[5].strip().removesuffix(" (deleted)") for f in fields if len(f) == 6}
    return sorted(p for p in paths
                  if p.endswith(".so") and os.sep + "binaries" + os.sep in p)


def guard_loaded() -> list[str]:
    """Hold every pythonfmu FMU library mapped now; each is released at interpreter exit
    (Linux only: elsewhere the binary's unload order is right). Returns the new ones."""
    if not sys.platform.startswith("linux"):
        return []
    new = []
    for path in loaded_fmu_libraries():
        if path in _HELD or path in _NOT_PYTHONFMU:
            continue
        try:  # RTLD_NOLOAD: a handle to the mapped library (by name), never a fresh load
            lib = ctypes.CDLL(path, mode=os.RTLD_NOLOAD | os.RTLD_LAZY)
        except OSError:
            continue
        try:
            release = getattr(lib, RELEASE_SYMBOL)
        except AttributeError:
            _NOT_PYTHONFMU.add(path)
            _ctypes.dlclose(lib._handle)  # give back the reference NOLOAD took
            continue
        release.argtypes, release.restype = [], None
        _HELD[path] = release
        new.append(path)
    if _HELD and not _REGISTERED:
        atexit.register(release_held)
        _REGISTERED.append(True)
    return new


def release_held() -> None:
    """Empty the global PyState of every held library (safe to call more than once)."""
    for release in _HELD.values():
        release()
