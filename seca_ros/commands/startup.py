"""Start-up of the ``seca`` processes that run compiled kernels.

numba's array support (``numba.np.arraymath``, loaded by the first call of any compiled
function) probes for BLAS by importing ``scipy.linalg``: about 0.2 s of a 1 s
``seca simulate``, for linear algebra that none of our kernels uses (they are scalar
loops; no ``np.dot``/``np.linalg`` inside ``@njit``). :func:`load_numba` imports that
module with ``scipy.linalg`` hidden for the moment of the probe, so numba records
"no BLAS"; ``scipy.linalg`` itself stays importable afterwards, as usual. Only our own
command processes (and the campaign's local workers) call it, never a Dask worker that
may run other people's kernels.
"""

from __future__ import annotations

import importlib.abc
import sys


class _HideScipyLinalg(importlib.abc.MetaPathFinder):
    def find_spec(self, name, path=None, target=None):  # noqa: ANN001 - importlib's signature
        if name == "scipy.linalg" or name.startswith("scipy.linalg."):
            raise ImportError("scipy.linalg hidden while numba starts (no BLAS needed)")
        return None


def load_numba() -> None:
    """Import numba and its array support, skipping the BLAS probe (see the module)."""
    if "numba.np.arraymath" in sys.modules or "scipy.linalg" in sys.modules:
        return                                     # too late, or nothing to save
    finder = _HideScipyLinalg()
    sys.meta_path.insert(0, finder)
    try:
        import numba.np.arraymath  # noqa: F401
    finally:
        sys.meta_path.remove(finder)
