"""Compiled CasADi Functions: C code generation, a C compiler, and an on-disk cache keyed by the Functions' hash.

``compiled(f)`` returns an external Function equal to ``f`` (and to its Jacobian, which integrators and solvers
ask for), evaluated by machine code instead of CasADi's virtual machine: about 5-7x faster for the model's right
-hand side. The first call for a model structure compiles (seconds; longer for many modes), later calls and other
processes load the cached library. The cache folder is ``$FLEXARM_CACHE`` or ``~/.cache/flexarm``.
"""

from __future__ import annotations

import contextlib
import fcntl
import functools
import hashlib
import os
import shutil
import subprocess
import tempfile
from pathlib import Path

import casadi as ca

from .errors import FlexarmError

def cache_dir() -> Path:
    return Path(os.environ.get("FLEXARM_CACHE", Path.home() / ".cache" / "flexarm"))


def compiler() -> str | None:
    """The C compiler used ($CC, else cc or gcc on the PATH), or None."""
    for name in (os.environ.get("CC"), "cc", "gcc"):
        if name and shutil.which(name):
            return name
    return None


def compiled(fn: ca.Function, flags: tuple[str, ...] = ("-O1",)) -> ca.Function:
    """``fn`` and its Jacobian as compiled machine code (cached on disk by the hash of the generated C, and in
    this process by the Function object, so repeated calls cost nothing)."""
    return _with_jacobian(fn, tuple(flags), str(cache_dir()))


@functools.lru_cache(maxsize=128)
def _with_jacobian(fn: ca.Function, flags: tuple[str, ...], folder: str) -> ca.Function:
    return _compiled((fn, fn.jacobian()), flags, folder)[0]


def is_cached(fn: ca.Function, flags: tuple[str, ...] = ("-O1",)) -> bool:
    """Whether ``compiled(fn, flags)`` finds its library (``fn`` with its Jacobian) in the cache: loading it costs
    milliseconds, compiling seconds."""
    return _jacobian_library(fn, tuple(flags), str(cache_dir())).exists()


@functools.lru_cache(maxsize=128)
def _jacobian_library(fn: ca.Function, flags: tuple[str, ...], folder: str) -> Path:
    return library_path((fn, fn.jacobian()), flags)


def compiled_alone(fn: ca.Function, flags: tuple[str, ...] = ("-O1",)) -> ca.Function:
    """``fn`` alone as compiled machine code, its derivatives by finite differences (CasADi's ``enable_fd``):
    compiling is ~20x cheaper than with the Jacobian (6-mode NLX ode: 5.6 s against 105 s), and an integrator's
    Newton iteration needs no exact Jacobian. Cached as ``compiled``."""
    library = _alone_library(fn, tuple(flags), str(cache_dir()))
    _ensure((fn,), tuple(flags), library)
    return _load_fd(fn.name(), str(library))


@functools.lru_cache(maxsize=128)
def _alone_library(fn: ca.Function, flags: tuple[str, ...], folder: str) -> Path:
    """``library_path((fn,), flags)``, once a Function: hashing serializes it (a 6-mode check's ode and output,
    ~30 ms at every ``simulate`` call of ``flexarm slew``)."""
    return library_path((fn,), flags)


@functools.lru_cache(maxsize=128)
def _load_fd(name: str, library: str) -> ca.Function:
    return ca.external(name, library, {"enable_fd": True})


def compiled_functions(fns: tuple[ca.Function, ...], flags: tuple[str, ...] = ("-O1",)) -> tuple[ca.Function, ...]:
    """The Functions ``fns`` (distinct names) compiled into one cached library, as external Functions in order."""
    return _compiled(tuple(fns), tuple(flags), str(cache_dir()))


def library_path(fns: tuple[ca.Function, ...], flags: tuple[str, ...] = ("-O1",)) -> Path:
    """Where the compiled library of ``fns`` lives in the cache: named by the hash of the Functions' serialized
    form (deterministic for the same expressions), the compiler flags and the CasADi version."""
    digest = hashlib.sha256()
    for fn in fns:
        digest.update(fn.serialize().encode())
    digest.update((" ".join(flags) + ca.__version__).encode())
    return cache_dir() / f"{fns[0].name()}_{digest.hexdigest()[:20]}.so"


@functools.lru_cache(maxsize=128)
def _compiled(fns: tuple[ca.Function, ...], flags: tuple[str, ...], folder: str) -> tuple[ca.Function, ...]:
    library = library_path(fns, flags)
    _ensure(fns, flags, library)
    return tuple(ca.external(fn.name(), str(library)) for fn in fns)


class NotCached(FlexarmError):
    """A library that ``cached_only`` forbids to build."""


_CACHED_ONLY = False


@contextlib.contextmanager
def cached_only():
    """Within: loading a compiled Function whose library is not cached raises NotCached instead of compiling it.
    ``flexarm slew`` so loads, before it forks, what its checks need when it is all cached: every forked process
    inherits it (~0.3 s a process of hashing and loading otherwise) and a fresh machine compiles in a fork."""
    global _CACHED_ONLY
    before, _CACHED_ONLY = _CACHED_ONLY, True
    try:
        yield
    finally:
        _CACHED_ONLY = before


def _ensure(fns: tuple[ca.Function, ...], flags: tuple[str, ...], library: Path) -> None:
    """Build ``library`` unless it is cached, one process at a time: the others wait for it (an exclusive lock on
    ``<library>.lock``) rather than compile it too (the forked jobs of ``flexarm slew`` ask for the same libraries
    at once on a fresh machine, where a second compile of the same code only slows the first)."""
    if library.exists():
        return
    if _CACHED_ONLY:
        raise NotCached(f"{library.name} is not cached")
    library.parent.mkdir(parents=True, exist_ok=True)
    with open(library.with_suffix(".lock"), "a") as lock:
        fcntl.flock(lock, fcntl.LOCK_EX)            # released when the file is closed
        if not library.exists():
            _build(fns, flags, library)


def _build(fns: tuple[ca.Function, ...], flags: tuple[str, ...], library: Path) -> None:
    cc = compiler()
    name = fns[0].name()
    if cc is None:
        raise FlexarmError(f"no C compiler found (set CC): cannot compile {name}; use compiled=False")
    with tempfile.TemporaryDirectory() as tmp:
        gen = ca.CodeGenerator("flexarm_fn.c", {"with_header": False})
        for fn in fns:
            gen.add(fn)
        gen.generate(tmp + os.sep)
        partial = Path(tmp, library.name)
        run = subprocess.run([cc, *flags, "-fPIC", "-shared", str(Path(tmp, "flexarm_fn.c")), "-o", str(partial),
                              "-lm"], capture_output=True, text=True)
        if run.returncode != 0:
            raise FlexarmError(f"compiling {name} failed: {run.stderr.strip().splitlines()[-1:]}")
        staged = library.parent / f"{library.name}.{os.getpid()}.tmp"
        shutil.move(str(partial), staged)
        os.replace(staged, library)                 # atomic: other processes see all or nothing
