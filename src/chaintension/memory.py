"""Large allocations without transparent-huge-page stalls (Linux).

NumPy advises the kernel to back every array of 4 MB or more with huge pages
(``madvise(MADV_HUGEPAGE)``). Where the kernel's ``transparent_hugepage/defrag`` setting is
``always``, ``madvise`` or ``defer+madvise``, faulting such memory in while no huge page is
free makes the kernel reclaim and compact memory synchronously, which can stall for
seconds (numpy/numpy#31590). Measured on this project's machines (``defrag = madvise``):
filling a fresh 0.8 GB array took 0.39-2.95 s with the advice and 0.25-0.29 s without;
keeping a 5 s run of a 16,000-element loop in memory took 0.87-0.99 s per simulated
second with it and 0.29-0.47 s without (``benchmarks/bench_linear_16k.py``).

:func:`avoid_hugepage_stalls` turns NumPy's advice off for the process where the kernel
would stall. It is process-wide state, so the library does not call it on import: the
command line does, and so do the benchmarks. NumPy's own switch is the environment
variable ``NUMPY_MADVISE_HUGEPAGE`` (read at import); when it is set it is respected and
nothing is changed.
"""

from __future__ import annotations

import os
from pathlib import Path

import numpy as np

__all__ = ["avoid_hugepage_stalls", "STALLING_DEFRAG_MODES"]

#: ``/sys/kernel/mm/transparent_hugepage/defrag`` modes that compact synchronously for
#: ``MADV_HUGEPAGE`` regions.
STALLING_DEFRAG_MODES = ("always", "madvise", "defer+madvise")

_DEFRAG = Path("/sys/kernel/mm/transparent_hugepage/defrag")


def _defrag_mode(path: Path) -> str | None:
    try:
        text = path.read_text()
    except OSError:
        return None
    chosen = [w[1:-1] for w in text.split() if w.startswith("[") and w.endswith("]")]
    return chosen[0] if chosen else None


def _numpy_setter():
    for mod in ("_core", "core"):
        multiarray = getattr(getattr(np, mod, None), "multiarray", None)
        setter = getattr(multiarray, "_set_madvise_hugepage", None)
        if setter is not None:
            return setter
    return None


def avoid_hugepage_stalls(*, defrag_path: Path = _DEFRAG) -> bool:
    """Turn off NumPy's huge-page advice where the kernel would compact synchronously.

    Returns
    -------
    bool
        True if the advice was turned off; False when ``NUMPY_MADVISE_HUGEPAGE`` is set
        (the user's choice), the kernel would not stall (or is not Linux), or this NumPy
        has no switch.
    """
    if "NUMPY_MADVISE_HUGEPAGE" in os.environ:
        return False
    if _defrag_mode(defrag_path) not in STALLING_DEFRAG_MODES:
        return False
    setter = _numpy_setter()
    if setter is None:
        return False
    setter(False)
    return True
