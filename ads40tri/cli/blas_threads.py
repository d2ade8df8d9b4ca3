"""One BLAS thread while the command line adjusts a small block.

The dense matrices of a block of a few dozen fixes are some hundred columns
wide (the reduced normal matrix, 6 per fix): one thread factors them in well
under a millisecond, and OpenBLAS's second thread only adds its start and
its waits. On a 2-core machine with other work on it, those waits are a
time slice each: measured under a load of 2.5, the Cholesky inverse of a
130-column matrix took 0.15 s with the default two threads and 0.0004 s
with one, and the in-process time of ``ads40tri adjust --no-blunder-detection
--no-covariances`` on the ``small`` block 0.71 s against 0.41 s.

The thread count of every OpenBLAS library the process has loaded (numpy's
and scipy's each have their own) is set through OpenBLAS's own
``openblas_set_num_threads`` (as ``threadpoolctl`` does it) and set back
afterwards. An ``OPENBLAS_NUM_THREADS`` or ``OMP_NUM_THREADS`` in the
environment wins: the threads are then left as it says. Where the loaded
libraries cannot be listed (no ``/proc/self/maps``) nothing changes.
"""

from __future__ import annotations

import ctypes
import os
from collections.abc import Callable, Iterator
from contextlib import contextmanager
from typing import Any

SMALL_FIXES = 100  # blocks with fewer fixes are adjusted with one BLAS thread (at most 600 reduced columns)
THREAD_VARIABLES = ("OPENBLAS_NUM_THREADS", "OMP_NUM_THREADS")  # set by the user: the threads are theirs
_NAMES = ("openblas", "scipy_openblas")  # the symbol prefixes: OpenBLAS's own and that of the scipy-openblas wheels
_SUFFIXES = ("", "64_")  # 32- and 64-bit integer builds


def _loaded_openblas() -> list[str]:
    """The paths of the OpenBLAS libraries loaded into this process (none where it cannot tell)."""
    try:
        with open("/proc/self/maps", encoding="utf-8", errors="replace") as fh:
            paths = {line.split(maxsplit=5)[-1].strip() for line in fh if "blas" in line.lower()}
    except OSError:
        return []
    # any library whose path names BLAS (Debian's OpenBLAS is .../openblas-pthread/libblas.so.3): those without
    # OpenBLAS's thread functions are left alone by _thread_functions
    return sorted(p for p in paths if p.startswith("/") and ".so" in os.path.basename(p))


def _thread_functions(path: str) -> tuple[Callable[[], Any], Callable[[int], Any]] | None:
    """``(get, set)`` of the thread count of one loaded library, or None if it has neither name."""
    try:
        lib = ctypes.CDLL(path, mode=os.RTLD_NOLOAD | os.RTLD_LOCAL)
    except OSError:
        return None
    for prefix in _NAMES:
        for suffix in _SUFFIXES:
            get = getattr(lib, f"{prefix}_get_num_threads{suffix}", None)
            put = getattr(lib, f"{prefix}_set_num_threads{suffix}", None)
            if get is not None and put is not None:
                get.restype, get.argtypes = ctypes.c_int, []
                put.restype, put.argtypes = None, [ctypes.c_int]
                return get, put
    return None


def _address(function: Any) -> int | None:
    """The address of a ctypes function (the same for every library that resolves it to one library)."""
    return ctypes.cast(function, ctypes.c_void_p).value


@contextmanager
def one_blas_thread(small: bool) -> Iterator[None]:
    """Hold every loaded OpenBLAS to one thread inside the block if ``small`` (and the environment is silent)."""
    if not small or any(os.environ.get(v) for v in THREAD_VARIABLES):
        yield
        return
    found = [f for f in map(_thread_functions, _loaded_openblas()) if f is not None]
    # a library linked to OpenBLAS (scipy's BLAS wrappers) finds the same functions: each library once
    held = list({_address(put): (get, put) for get, put in found}.values())
    before = [get() for get, _ in held]
    for _, put in held:
        put(1)
    try:
        yield
    finally:
        for (_, put), n in zip(held, before):
            put(n)


__all__ = ["SMALL_FIXES", "one_blas_thread"]
