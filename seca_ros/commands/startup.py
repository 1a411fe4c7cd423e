"""Start-up of the ``seca`` processes that run compiled kernels.

numba's array support (``numba.np.arraymath``, loaded by the first call of any compiled
function) probes for BLAS by importing ``scipy.linalg``: about 0.2 s of a 1 s
``seca simulate``, for linear algebra that none of our kernels uses (they are scalar
loops; no ``np.dot``/``np.linalg`` inside ``@njit``). :func:`load_numba` imports that
module with ``scipy.linalg`` hidden for the moment of the probe, so numba records
"no BLAS"; ``scipy.linalg`` itself stays importable afterwards, as usual. Only our own
command processes (and the campaign's local workers) call it, never a Dask worker that
may run other people's kernels.

The same holds for ``coverage`` (0.04-0.08 s, installed with the test tools): numba
imports it only to report compiled lines to a coverage run already in progress, and such
a run has imported it before us (then it is in ``sys.modules`` and nothing is hidden).
"""

from __future__ import annotations

import importlib.abc
import sys

_HIDDEN = ("scipy.linalg", "coverage")


class _HideUnused(importlib.abc.MetaPathFinder):
    def find_spec(self, name, path=None, target=None):  # noqa: ANN001 - importlib's signature
        if any(name == h or name.startswith(h + ".") for h in _HIDDEN):
            raise ImportError(f"{name} hidden while numba starts (not needed by our kernels)")
        return None


def load_numba() -> None:
    """Import numba and its array support, skipping the BLAS probe and the coverage hook
    (see the module)."""
    if "numba.np.arraymath" in sys.modules or "scipy.linalg" in sys.modules:
        return                                     # too late, or nothing to save
    finder = _HideUnused()
    sys.meta_path.insert(0, finder)
    try:
        import numba.np.arraymath  # noqa: F401
    finally:
        sys.meta_path.remove(finder)


def load_kernels(csv: bool = True) -> None:
    """Load the estimators' compiled loop (and the CSV formatter's) from numba's cache
    now: the first call of each costs 0.1-0.2 s. ``seca analyze`` calls this while its
    child still reads the bag, time it would otherwise spend waiting. One sample with the
    shipped parameters: the compiled signatures do not depend on their values."""
    import numpy as np

    from seca_ros.estimation.bank import EstimatorBank
    from seca_ros.params import load_params

    one = np.zeros(1)
    EstimatorBank(load_params()).run_batch(np.zeros(1, np.int64), one, one, one)
    if csv:
        from seca_ros.report.csv_format import format_rows

        format_rows(np.zeros((1, 2)))
