"""The floating-point variants of this CPU that a test can run: OpenBLAS kernels and numpy's SIMD targets.

numpy's bundled OpenBLAS picks a kernel for the CPU at run time (``OPENBLAS_CORETYPE`` overrides it),
and numpy dispatches its own loops to the best SIMD target found (``NPY_DISABLE_CPU_FEATURES`` turns
targets off).  Each variant is an environment to run a test under; one the CPU cannot execute (an
AVX-512 kernel on an AVX2 machine would die of SIGILL) is reported with the reason instead.
"""
from __future__ import annotations

from pathlib import Path
from typing import Dict, List, Optional, Tuple

#: OpenBLAS kernel -> the /proc/cpuinfo flags it executes (the newest instruction set it uses)
OPENBLAS_KERNELS = {
    "Prescott": ("pni",),  # SSE3 is "pni" in /proc/cpuinfo
    "Nehalem": ("sse4_2",),
    "Sandybridge": ("avx",),
    "Haswell": ("avx2", "fma"),
    "SkylakeX": ("avx512f",),
    "SapphireRapids": ("avx512f", "avx512_fp16"),
}
#: numpy's AVX-512 dispatch targets (numpy 2.x names, as ``np.show_runtime()`` reports them)
NUMPY_AVX512 = ("X86_V4", "AVX512_ICL", "AVX512_SPR")
NUMPY_AVX2 = ("X86_V3",)


def cpu_flags() -> set:
    try:
        text = Path("/proc/cpuinfo").read_text()
    except OSError:
        return set()
    for line in text.splitlines():
        if line.startswith("flags"):
            return set(line.split(":", 1)[1].split())
    return set()


def cpu_model() -> str:
    try:
        for line in Path("/proc/cpuinfo").read_text().splitlines():
            if line.startswith("model name"):
                return line.split(":", 1)[1].strip()
    except OSError:
        pass
    return "unknown"


def _numpy_found() -> Dict[str, bool]:
    try:
        from numpy._core import _multiarray_umath as m  # numpy 2
    except ImportError:  # numpy 1.x
        from numpy.core import _multiarray_umath as m
    return {k: bool(v) for k, v in m.__cpu_features__.items()}


def variants() -> List[Tuple[str, Dict[str, str], Optional[str]]]:
    """(name, environment, reason it cannot run here or None) for every variant."""
    flags = cpu_flags()
    found = _numpy_found()
    out = []
    for kernel, need in OPENBLAS_KERNELS.items():
        missing = [f for f in need if f not in flags]
        out.append((f"openblas-{kernel}", {"OPENBLAS_CORETYPE": kernel},
                    f"this CPU lacks {', '.join(missing)}" if missing else None))
    for label, targets in (("numpy-no-avx512", NUMPY_AVX512), ("numpy-no-avx2", NUMPY_AVX2)):
        have = [t for t in targets if found.get(t)]
        out.append((label, {"NPY_DISABLE_CPU_FEATURES": " ".join(have)},
                    None if have else f"numpy finds none of {', '.join(targets)} on this CPU"))
    return out


def runnable() -> List[Tuple[str, Dict[str, str]]]:
    return [(n, env) for n, env, why in variants() if why is None]
