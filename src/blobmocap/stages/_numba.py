"""The numba decorators of the stages' kernels (stages/_kernels.py, _associate_kernels.py,
_fuse_kernels.py), in one place.

Only decorators live here, no compiled code: numba's cache checks the source file of the
function it compiles, not the files of the functions that one calls, so compiled code is
not shared across the kernel files (a change in one would leave the others' caches stale).
"""

from __future__ import annotations

import warnings

import numba

#: numba options of every kernel: no GIL; numpy's error model (0 / 0 is NaN, no
#: ZeroDivisionError checks: the kernels divide by counts, areas and lengths checked
#: beforehand, and eq. 4 needs the NaN where no ray is left), which also shortens
#: compilation.
OPTIONS = {"nogil": True, "error_model": "numpy"}


def jit(func):
    """A kernel called from Python: ``numba.njit(cache=True, ...)``, or without the cache
    where no cache folder is writable (numba raises RuntimeError at decoration then; the
    kernels still work, compiled once per process)."""
    try:
        with warnings.catch_warnings():
            warnings.simplefilter("ignore", numba.NumbaWarning)
            return numba.njit(cache=True, **OPTIONS)(func)
    except RuntimeError:
        return numba.njit(cache=False, **OPTIONS)(func)


def helper(func):
    """A function called from kernels only (compiled into, and cached with, them)."""
    return numba.njit(cache=False, **OPTIONS)(func)
