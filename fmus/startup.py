"""Start-up checks of an FMU: say in one logged line why it cannot run on this host.

pythonfmu 0.7.0 gives an FMU no way to explain a failed fmi2Instantiate: its binary logs
the Python exception of a failed import or constructor only when the host switched
logging on (and then as a two-line repr), and the messages a constructor queues with
`Fmi2Slave.log` are never delivered, because the queue is read only after a successful
call. So the entry script of each FMU (`fmus/bundle.py` writes it, with this file's code
after the marker below embedded in it) checks the host before it imports anything of the
block, catches the import's exception, and its slave's constructor then logs one line
naming the cause and the fix through the host's own fmi2CallbackLogger, whatever
loggingOn says, and raises, so fmi2Instantiate returns NULL. The line goes out with
status fmi2Error and category logStatusError.

Reaching the host's logger: pythonfmu passes the constructor `logger=`, the address of
its C++ `Fmi2Logger` (linux64 binary, GCC/libstdc++ with the C++11 ABI): the instance
name (a std::string) at offset 0x10 and the host's `fmi2CallbackFunctions*` at 0x48, as
its `Fmi2Logger::debugLog` reads them. The layout is checked against the instance name
before the pointer is used; where it does not match (another pythonfmu, Windows) the
line is only the exception's text, which pythonfmu logs if logging is on.

Standard library only: this code runs where nothing else may be importable. Tested in
tests/test_fmu_startup_errors.py.
"""

from __future__ import annotations

# -- embedded into each entry script from here on ----------------------------------------
import os as _os


class FmuStartupError(RuntimeError):
    """An FMU cannot start on this host; the message is the one line logged."""

    def __repr__(self) -> str:  # what pythonfmu logs as the reason of its fmi2Fatal
        return f"FmuStartupError: {self}"


def _version_text(version: tuple) -> str:
    return ".".join(str(v) for v in version)


def check_host(fmu: dict, resources: str) -> str | None:
    """The reason this FMU cannot run here before anything is imported, or None: a
    Python older than the bundled code needs, or a file of the bundle missing."""
    import sys

    model, here = fmu["model"], tuple(sys.version_info[:3])
    if here[:2] < tuple(fmu["requires_python"]):
        return (f"{model} needs Python >= {_version_text(fmu['requires_python'])} but runs in "
                f"Python {_version_text(here)} (the FMU was built with Python "
                f"{_version_text(fmu['python'])}: run the host with that Python)")
    missing = [f for f in fmu["files"] if not _os.path.isfile(_os.path.join(resources, f))]
    if missing:
        more = f" and {len(missing) - 1} more of its files are" if len(missing) > 1 else " is"
        return (f"{model}'s resources folder is damaged: resources/{missing[0]}{more} missing"
                f" ({_fresh_copy(model)})")
    return None


def _fresh_copy(model: str) -> str:
    return f"get a fresh copy of {model}.fmu or rebuild it: python -m fmus.build {model}"


def _one_line(text: str) -> str:
    return " ".join(str(text).split())


def _bundled_place(exc: BaseException, resources: str) -> str | None:
    """`resources/<file>:<line>` of the innermost frame (or syntax error) in a file of
    the FMU's resources, or None if the error arose outside them."""
    places = []
    tb = exc.__traceback__
    while tb is not None:
        places.append((tb.tb_frame.f_code.co_filename, tb.tb_lineno))
        tb = tb.tb_next
    if isinstance(exc, SyntaxError) and exc.filename:
        places.append((exc.filename, exc.lineno))
    root = _os.path.abspath(resources) + _os.sep
    for filename, line in reversed(places):
        path = _os.path.abspath(filename)
        if path.startswith(root) and not path.endswith("_slave.py"):
            return f"resources/{path[len(root):]}:{line}"
    return None


def import_failure(fmu: dict, exc: BaseException, resources: str) -> str:
    """The one line for an exception raised while the entry script imported the block."""
    import sys

    model = fmu["model"]
    built, here = _version_text(fmu["python"]), _version_text(sys.version_info[:3])
    other_python = tuple(fmu["python"])[:2] != tuple(sys.version_info[:2])
    versions = f"the FMU was built with Python {built} and runs in Python {here}"
    name = getattr(exc, "name", None) if isinstance(exc, ModuleNotFoundError) else None
    root = (name or "").split(".")[0]
    if root and root in fmu["requirements"]:
        return (f"{model} needs the Python package {root} (resources/requirements.txt lists "
                f"all: pythonfmu deploy -f {model}.fmu)")
    if root in (fmu["package"], "pythonfmu"):
        return (f"{model}'s resources folder is damaged: resources/{root} cannot be imported"
                f" ({_fresh_copy(model)})")
    if root:
        fix = (f"pip install {root}, or run the host with Python {built}: {versions}"
               if other_python else f"not in resources/requirements.txt: pip install {root}")
        return f"{model} needs the Python module {name} ({fix})"
    rebuild = (f"{versions}: run the host with Python {built} or rebuild the FMU with this "
               f"one: python -m fmus.build {model}")
    what = f"{type(exc).__name__}: {_one_line(exc)}"
    place = _bundled_place(exc, resources)
    if place is None:  # raised inside a third-party package or the standard library
        fix = rebuild if other_python else (f"a package it imports is broken here; resources/"
                                            f"requirements.txt lists them: pythonfmu deploy "
                                            f"-f {model}.fmu")
        return f"{model} cannot import its block: {what} ({fix})"
    fix = rebuild if other_python else f"the FMU is damaged: {_fresh_copy(model)}"
    return f"{model} cannot import its bundled code: {what} at {place} ({fix})"


def start_failure(fmu: dict, exc: BaseException) -> str:
    """The one line for an exception raised while the slave was created."""
    model = fmu["model"]
    return (f"{model} cannot create its slave: {type(exc).__name__}: {_one_line(exc)} "
            f"({_fresh_copy(model)}; if that does not help, report it with "
            f"resources/build_hash.txt)")


def failing_base() -> type:
    """The base of an FMU's slave class when its block cannot be imported: pythonfmu
    picks the class of the entry script with a class named Fmi2Slave deepest in its MRO
    and cannot instantiate one without do_step."""
    try:
        from pythonfmu.fmi2slave import Fmi2Slave as base
    except Exception:  # noqa: BLE001 - a damaged bundle: the failure says so
        base = object

    class Fmi2Slave(base):
        def do_step(self, current_time: float, step_size: float) -> bool:
            return False

    return Fmi2Slave


def host_logger(kwargs: dict):
    """A function logging one message through the host's fmi2CallbackLogger, reached
    through pythonfmu 0.7.0's logger (see the module docstring), or None."""
    import ctypes
    import sys

    address, name = kwargs.get("logger"), kwargs.get("instance_name")
    if not (isinstance(address, int) and address and isinstance(name, str)
            and sys.platform.startswith("linux") and sys.maxsize > 2**32):
        return None
    raw = name.encode()
    size = ctypes.c_size_t.from_address(address + 0x18).value
    text = ctypes.c_void_p.from_address(address + 0x10).value
    short = len(raw) < 16  # libstdc++ keeps a short string in the object itself
    if size != len(raw) or not text or (short and text != address + 0x20):
        return None
    if ctypes.string_at(text, size) != raw:
        return None
    functions = ctypes.c_void_p.from_address(address + 0x48).value
    if not functions:
        return None
    function = ctypes.c_void_p.from_address(functions).value
    environment = ctypes.c_void_p.from_address(functions + 0x20).value
    if not function:
        return None
    prototype = ctypes.CFUNCTYPE(None, ctypes.c_void_p, ctypes.c_char_p, ctypes.c_int,
                                 ctypes.c_char_p, ctypes.c_char_p)
    logger = prototype(function)

    def log(message: str) -> None:  # the host formats it like printf: no stray %
        logger(environment, raw, 3, b"logStatusError", message.replace("%", "%%").encode())

    return log


def start(parent, failure: str | None, fmu: dict, kwargs: dict) -> None:
    """The constructor of an FMU's slave: log the failure found at import, or the one
    of `parent.__init__`, through the host's logger, and raise; else nothing."""
    if failure is None:
        try:
            parent.__init__(**kwargs)
            return
        except Exception as exc:  # noqa: BLE001 - reported, then raised again
            failure, cause = start_failure(fmu, exc), exc
    else:
        cause = None
    try:
        log = host_logger(kwargs)
        if log is not None:
            log(failure)
    except Exception:  # noqa: BLE001, S110 - the exception below still says it
        pass
    raise FmuStartupError(failure) from cause
