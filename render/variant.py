"""Mitsuba variant selection, in one place: find a usable libLLVM, then pick the variant.

Dr.Jit's LLVM backend (Mitsuba's fast CPU variants ``llvm_*``) needs a libLLVM >= 16; loading
LLVM 14 or 15 has been seen to abort the whole process.  Dr.Jit reads ``DRJIT_LIBLLVM_PATH`` once,
when it is first imported, so :func:`configure` must run before anything imports ``drjit`` or
``mitsuba``.  Every module of the project gets Mitsuba through :func:`mitsuba_module`.

Selection order:

1. ``DRJIT_LIBLLVM_PATH`` when the user set it (kept only if it is not LLVM 14/15);
2. the system's libLLVM >= 16 (Debian/Ubuntu ``libllvm16``..``libllvm19`` and later);
3. none found: Dr.Jit is pointed at no library (it can then never load an old one) and the
   ``scalar_rgb`` variant is used, with a one-line warning.
"""

from __future__ import annotations

import functools
import glob
import logging
import os
import re
import sys
from dataclasses import dataclass
from pathlib import Path
from types import ModuleType

from core.errors import InputError

log = logging.getLogger(__name__)

#: The variant used when libLLVM >= 16 is available.
FAST_VARIANT = "llvm_ad_rgb"
#: The variant used without it (slow, but needs nothing).
FALLBACK_VARIANT = "scalar_rgb"
#: Oldest LLVM major version Dr.Jit may load.
MIN_LLVM_MAJOR = 16
#: Where libLLVM is looked for, newest first within each pattern.
LLVM_GLOBS = (
    "/usr/lib/x86_64-linux-gnu/libLLVM-[0-9]*.so",
    "/usr/lib/x86_64-linux-gnu/libLLVM.so.[0-9]*",
    "/usr/lib/aarch64-linux-gnu/libLLVM-[0-9]*.so",
    "/usr/lib/aarch64-linux-gnu/libLLVM.so.[0-9]*",
    "/usr/lib/llvm-[0-9]*/lib/libLLVM.so",
    "/usr/lib/llvm-[0-9]*/lib/libLLVM-[0-9]*.so",
    "/usr/lib64/libLLVM-[0-9]*.so",
    "/usr/lib64/libLLVM.so.[0-9]*",
    "/opt/homebrew/opt/llvm/lib/libLLVM.dylib",
    "/usr/local/opt/llvm/lib/libLLVM.dylib",
)
#: A path that exists nowhere: Dr.Jit then finds no LLVM and never falls back to an old one.
NO_LLVM = "/nonexistent/libLLVM-disabled.so"
_ENV = "DRJIT_LIBLLVM_PATH"


@dataclass(frozen=True)
class VariantInfo:
    """What :func:`configure` chose."""

    variant: str
    """The Mitsuba variant in use (``llvm_ad_rgb`` or ``scalar_rgb``)."""
    llvm_path: str | None
    """The libLLVM Dr.Jit was pointed at, or None."""
    reason: str
    """One line saying why this variant was chosen."""


def llvm_major_version(path: str | Path) -> int | None:
    """LLVM major version read from a library path (``libLLVM-19.so``, ``llvm-17/lib``, ``.so.18.1``)."""
    text = str(path)
    for pattern in (r"libLLVM-(\d+)", r"libLLVM\.so\.(\d+)", r"llvm-(\d+)/", r"llvm@(\d+)/"):
        match = re.search(pattern, text)
        if match:
            return int(match.group(1))
    real = os.path.realpath(text)
    if real != text:
        return llvm_major_version(real)
    return None


def find_libllvm(patterns: tuple[str, ...] = LLVM_GLOBS) -> str | None:
    """The newest libLLVM >= :data:`MIN_LLVM_MAJOR` on this machine, or None."""
    found: list[tuple[int, str]] = []
    for pattern in patterns:
        for path in glob.glob(pattern):
            major = llvm_major_version(path)
            if major is not None and major >= MIN_LLVM_MAJOR and os.path.isfile(path):
                found.append((major, path))
    return max(found)[1] if found else None


def choose_llvm(environ: dict[str, str] | os._Environ = os.environ) -> tuple[str | None, str]:
    """(libLLVM path or None, one-line reason), honouring a usable user-set ``DRJIT_LIBLLVM_PATH``.

    A user path that is LLVM 14/15 or missing is ignored (with the reason) and the system searched.
    """
    user = environ.get(_ENV)
    rejected = ""
    if user and user != NO_LLVM:
        major = llvm_major_version(user)
        if major is not None and major < MIN_LLVM_MAJOR:
            rejected = f"{_ENV}={user} is LLVM {major} (< {MIN_LLVM_MAJOR}, crashes Dr.Jit), ignored; "
        elif not os.path.isfile(user):
            rejected = f"{_ENV}={user} does not exist, ignored; "
        else:
            return user, f"{_ENV} set by the user"
    path = find_libllvm()
    if path is None:
        return None, f"{rejected}no libLLVM >= {MIN_LLVM_MAJOR} found (install libllvm19)"
    return path, f"{rejected}found on the system"


@functools.cache
def configure(variant: str | None = None) -> VariantInfo:
    """Point Dr.Jit at a safe libLLVM, import Mitsuba and set its variant (once per process).

    Args:
        variant: an explicit Mitsuba variant (``--variant``); None chooses automatically.
    """
    if "drjit" in sys.modules and _ENV not in os.environ:
        log.warning("drjit was imported before render.variant.configure(); LLVM choice may be unsafe")
    llvm_path, reason = choose_llvm()
    os.environ[_ENV] = llvm_path or NO_LLVM
    import mitsuba as mi

    if variant is not None:  # the user's explicit choice: refuse what cannot work
        if variant not in mi.variants():
            raise InputError(f"unknown Mitsuba variant {variant!r} (available: {', '.join(mi.variants())})")
        if variant.startswith("llvm_") and llvm_path is None:
            raise InputError(f"variant {variant} needs libLLVM >= {MIN_LLVM_MAJOR}: {reason}")
        try:
            mi.set_variant(variant)
        except (ImportError, RuntimeError) as exc:  # e.g. cuda_* without a CUDA driver / GPU
            backend = "CUDA (an NVIDIA GPU and driver)" if variant.startswith("cuda_") else "its backend"
            raise InputError(f"variant {variant} is not usable on this machine: it needs {backend} "
                             f"({str(exc).splitlines()[0]})") from None
        return VariantInfo(variant=variant, llvm_path=llvm_path, reason="chosen explicitly")
    candidates = preferred_variants(llvm_path is not None, cuda_present(), tuple(mi.variants()))
    if llvm_path is None and candidates[0] == FALLBACK_VARIANT:
        log.warning("Mitsuba: %s; using the slow %s variant", reason, FALLBACK_VARIANT)
    for k, variant in enumerate(candidates):
        try:
            mi.set_variant(variant)
        except (ImportError, AttributeError, ValueError, RuntimeError) as exc:
            if k == len(candidates) - 1:
                raise
            log.warning("Mitsuba variant %s unavailable (%s); trying %s", variant, exc, candidates[k + 1])
            reason = f"{variant} failed: {exc}"
            continue
        if variant == CUDA_VARIANT:
            reason = "an NVIDIA GPU is present"
        return VariantInfo(variant=variant, llvm_path=llvm_path, reason=reason)
    raise RuntimeError("no Mitsuba variant could be set")  # unreachable: the last candidate raises


#: Mitsuba's GPU variant, chosen first when an NVIDIA GPU is present.
CUDA_VARIANT = "cuda_ad_rgb"


def cuda_present() -> bool:
    """Whether an NVIDIA GPU and its driver are visible (device nodes or the driver library), cheaply."""
    if os.environ.get("CUDA_VISIBLE_DEVICES", None) in ("", "-1"):
        return False
    return Path("/dev/nvidiactl").exists() or Path("/proc/driver/nvidia/version").exists()


def preferred_variants(llvm_ok: bool, cuda: bool, available: tuple[str, ...]) -> list[str]:
    """Variants to try, best first: CUDA when a GPU is present, then LLVM when libLLVM is safe, then scalar."""
    order = ([CUDA_VARIANT] if cuda and CUDA_VARIANT in available else [])
    order += [FAST_VARIANT] if llvm_ok else []
    return order + [FALLBACK_VARIANT]


def mitsuba_module(variant: str | None = None) -> ModuleType:
    """The ``mitsuba`` module with its variant set (see :func:`configure`)."""
    info = configure(variant)
    import mitsuba as mi

    if mi.variant() != info.variant:
        mi.set_variant(info.variant)
    return mi


def set_thread_count(threads: int) -> int:
    """Set Dr.Jit's worker threads (0 keeps its default, all cores); return the count in use."""
    import drjit as dr

    if threads > 0:
        dr.set_thread_count(threads)
    return int(dr.thread_count())
