"""Keep freed memory in the process instead of handing it back to the kernel after every step.

A training step of 3D43D allocates and frees ~150-200 MB of activations. glibc's ``malloc``
serves blocks above its mmap threshold with fresh ``mmap`` calls and trims the heap's top
on ``free``, so every step maps those pages again and the kernel zero-fills them: ~40k minor
page faults and 0.15-0.2 s of system time per step on the 2-core benchmark machine
(``benchmarks/bench_train.py`` prints both). :func:`keep_freed_memory` serves every block from
the heap (no ``mmap`` per block) and raises the trim threshold, so the pages stay mapped and are reused. The process's
peak memory is unchanged; its resident size stays near that peak between steps.

It acts only on glibc (Linux); elsewhere it does nothing. ``3D43D_MALLOC=default`` in the
environment keeps glibc's defaults (the benchmark's baseline).
"""

from __future__ import annotations

import ctypes
import ctypes.util
import functools
import os

# mallopt parameters (glibc's malloc.h)
M_TRIM_THRESHOLD = -1
M_TOP_PAD = -2
M_MMAP_THRESHOLD = -3
M_MMAP_MAX = -4

#: blocks up to this size come from the heap (glibc's largest allowed mmap threshold is 32 MiB
#: on 64-bit; larger values are refused, so this is that maximum) ...
MMAP_THRESHOLD = 32 << 20
# ... and ``M_MMAP_MAX`` 0 sends larger ones to the heap too: the cpu preset's full-resolution
# U-Net feature maps (8 objects x 4 views x 64 channels x 64^2 float32) are 33.5 MB, just above it.
#: the heap's free top is given back only above this size
TRIM_THRESHOLD = 1 << 30
#: extra bytes requested from the kernel whenever the heap grows
TOP_PAD = 64 << 20


@functools.cache
def keep_freed_memory() -> bool:
    """Tune glibc's malloc for repeated large allocations (once per process); True when applied."""
    if os.environ.get("3D43D_MALLOC") == "default":
        return False
    name = ctypes.util.find_library("c")
    try:
        libc = ctypes.CDLL(name or "libc.so.6")
        mallopt = libc.mallopt
    except (OSError, AttributeError):  # not glibc (macOS, Windows, musl without mallopt)
        return False
    mallopt.argtypes, mallopt.restype = [ctypes.c_int, ctypes.c_int], ctypes.c_int
    return all(mallopt(param, value) == 1 for param, value in (
        (M_MMAP_THRESHOLD, MMAP_THRESHOLD), (M_MMAP_MAX, 0), (M_TRIM_THRESHOLD, TRIM_THRESHOLD), (M_TOP_PAD, TOP_PAD)))
