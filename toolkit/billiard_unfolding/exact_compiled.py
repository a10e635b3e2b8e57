"""The closed form's impact search at compiled speed: ``fmu/exact/impact_search.c`` with :mod:`ctypes`.

:mod:`billiard_unfolding.exact` computes every number of the model (the errors at the
anchors, the Taylor matrices, the reference, the tolerances) and passes them as arrays;
the C file holds only the generic search (Horner evaluation of the given series, the
growth bound, the sign changes of ``dq``, safeguarded Newton to the lattice lines, the
sort, the state at each crossing, the corner pairs), the same steps as the numpy path of
:mod:`~billiard_unfolding.exact`, which stays the fallback and the reference of the tests.

The library is built with :func:`billiard_unfolding.fmu.build.build_loop_library` into
``$BILLIARD_NATIVE_DIR/exact`` (default ``~/.cache/billiard-unfolding/native/exact``), in a
folder named by the digest of its source and flags: once per machine and version (well
under a second), shared by processes.  :func:`library` raises
:class:`CompiledSearchError` where it cannot be built or loaded (no C compiler, the source
not installed, a compile error); the failure is remembered for the process, so the
fallback costs nothing after the first call.
"""

from __future__ import annotations

import ctypes
import threading
from pathlib import Path

__all__ = ["ABI", "CompiledSearchError", "library", "reset"]

#: the version of the C interface this module calls (``cf_abi()`` of the library)
ABI = 3

#: ``cf_impacts`` return codes (``CF_*`` of ``impact_search.c``)
OK, FULL, REACH, SIZES = 0, 1, 2, 3


class CompiledSearchError(RuntimeError):
    """The compiled impact search cannot be built or loaded (no C compiler, a compile error)."""


def _source() -> bytes:
    from ._resources import resource_dir

    try:
        src = resource_dir("billiard_unfolding.fmu.sources", "the FMU C sources")
        return (src / "exact" / "impact_search.c").read_bytes()
    except (FileNotFoundError, OSError) as exc:
        raise CompiledSearchError(f"the compiled impact search's source is not installed: {exc}") from None


def _load(so: Path) -> ctypes.CDLL:
    lib = ctypes.CDLL(str(so))
    vp = ctypes.c_void_p
    lib.cf_impacts.restype = ctypes.c_int
    lib.cf_impacts.argtypes = [vp, vp, vp, vp, vp, vp, vp, vp]
    lib.cf_abi.restype = ctypes.c_int
    lib.cf_abi.argtypes = []
    if lib.cf_abi() != ABI:
        raise CompiledSearchError(f"the compiled impact search {so} has interface {lib.cf_abi()}, not {ABI}")
    return lib


_state: dict[str, object] = {}
_lock = threading.Lock()


def library() -> ctypes.CDLL:
    """The compiled search (built into the cache on first use), with its ``ctypes`` signatures.

    Raises :class:`CompiledSearchError` if it cannot be built or loaded; the error is kept and
    raised again on every later call in this process.
    """
    hit = _state.get("lib")
    if hit is not None:
        return hit  # type: ignore[return-value]
    with _lock:
        if "error" in _state:
            raise CompiledSearchError(_state["error"])
        try:
            _state["lib"] = _build_and_load()
        except CompiledSearchError as exc:
            _state["error"] = str(exc)
            raise
        return _state["lib"]  # type: ignore[return-value]


def _build_and_load() -> ctypes.CDLL:
    from .fmu.build import BuildError, cached_loop_library, native_cache_dir

    root = native_cache_dir("exact")
    try:
        so = cached_loop_library(root, {"impact_search.c": _source()}, "libexact.so",
                                 "the closed form's impact search", CompiledSearchError)
    except BuildError as exc:
        raise CompiledSearchError(str(exc)) from None
    except OSError as exc:  # an unwritable cache
        raise CompiledSearchError(f"cannot build the compiled impact search in {root}: {exc}") from None
    try:
        return _load(so)
    except OSError as exc:  # a library that does not load (another machine's build in a shared cache)
        raise CompiledSearchError(f"cannot load the compiled impact search {so}: {exc}") from None


def reset() -> None:
    """Forget the loaded library and any build failure (the next :func:`library` call tries again)."""
    with _lock:
        _state.clear()
