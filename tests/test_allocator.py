"""core/allocator.py: large freed blocks stay in the heap for reuse instead of going back to the kernel.

Each case runs in a fresh process (malloc's settings are per process): it allocates a 20 MiB
block with libc's malloc, frees it, and reports how far the program break (the heap's end)
moved at each point. glibc's defaults serve such a block with its own mmap (the break does not
move) and unmap it on free; tuned, it comes from the heap and the heap keeps it when freed.
(The page faults this saves in a training step are measured by benchmarks/bench_train.py.)
"""

import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]

PROBE = """
import ctypes, sys
sys.path.insert(0, {root!r})
from core.allocator import keep_freed_memory
libc = ctypes.CDLL("libc.so.6")
libc.sbrk.restype = libc.malloc.restype = ctypes.c_void_p
libc.sbrk.argtypes, libc.malloc.argtypes, libc.free.argtypes = [ctypes.c_long], [ctypes.c_size_t], [ctypes.c_void_p]
applied = keep_freed_memory() if sys.argv[1] == "tuned" else None
start = libc.sbrk(0)
block = libc.malloc(20 << 20)
grown = libc.sbrk(0) - start
libc.free(block)
kept = libc.sbrk(0) - start
print(applied, grown >> 20, kept >> 20)
"""

linux_only = pytest.mark.skipif(not sys.platform.startswith("linux"), reason="glibc's malloc is what the module tunes")


def probe(mode: str) -> tuple[str, int, int]:
    """(applied, MiB the heap grew for the block, MiB it still holds after the free)."""
    out = subprocess.run([sys.executable, "-c", PROBE.format(root=str(ROOT)), mode], capture_output=True, text=True,
                         check=True).stdout.split()
    return out[0], int(out[1]), int(out[2])


@linux_only
def test_glibc_defaults_map_a_large_block_outside_the_heap():
    """The control: without tuning the block is mmapped, so each step maps (and zero-fills) it again."""
    assert probe("default") == ("None", 0, 0)


@linux_only
def test_tuned_heap_serves_and_keeps_a_large_block():
    applied, grown, kept = probe("tuned")
    assert applied == "True"
    assert grown >= 20  # served from the heap (the top pad may add more)
    assert kept == grown  # nothing trimmed on free: the next step reuses the same pages

