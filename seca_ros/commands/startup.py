"""Start-up of the ``seca`` processes that run compiled kernels or draw figures.

numba's array support (``numba.np.arraymath``, loaded by the first call of any compiled
function) probes for BLAS by importing ``scipy.linalg``: about 0.2 s of a 1 s
``seca simulate``, for linear algebra that none of our kernels uses (they are scalar
loops; no ``np.dot``/``np.linalg`` inside ``@njit``). :func:`load_numba` imports that
module with ``scipy.linalg`` hidden for the moment of the probe, so numba records
"no BLAS"; ``scipy.linalg`` itself stays importable afterwards, as usual. Only our own
command processes (and the campaign's local workers) call it, never a Dask worker that
may run other people's kernels. :func:`load_matplotlib` does the same for the 3-D
projection in the processes that draw seca's figures.

The same holds for ``coverage`` (0.04-0.08 s, installed with the test tools): numba
imports it only to report compiled lines to a coverage run already in progress, and such
a run has imported it before us (then it is in ``sys.modules`` and nothing is hidden).
"""

from __future__ import annotations

import contextlib
import importlib.abc
import sys
import warnings


class _Hide(importlib.abc.MetaPathFinder):
    def __init__(self, names: tuple[str, ...], why: str) -> None:
        self.names, self.why = names, why

    def find_spec(self, name, path=None, target=None):  # noqa: ANN001 - importlib's signature
        if any(name == h or name.startswith(h + ".") for h in self.names):
            raise ImportError(f"{name} hidden: {self.why}")
        return None


@contextlib.contextmanager
def hidden(*names: str, why: str = "not needed here"):
    """Modules (and their submodules) that cannot be imported inside the block; what is
    already imported stays as it is, and afterwards all import as usual."""
    finder = _Hide(names, why)
    sys.meta_path.insert(0, finder)
    try:
        yield
    finally:
        sys.meta_path.remove(finder)


def load_numba() -> None:
    """Import numba and its array support, skipping the BLAS probe and the coverage hook
    (see the module)."""
    if "numba.np.arraymath" in sys.modules or "scipy.linalg" in sys.modules:
        return                                     # too late, or nothing to save
    with hidden("scipy.linalg", "coverage", why="numba starts; our kernels need neither"):
        import numba.np.arraymath  # noqa: F401


def load_matplotlib() -> None:
    """Import what the Agg figure needs, without the 3-D projection that
    ``matplotlib.projections`` loads (0.02-0.03 s; ``mpl_toolkits.mplot3d``, which no seca
    figure uses). Only the figure's own child process calls this."""
    with hidden("mpl_toolkits.mplot3d", why="no 3-D axes in seca's figures"), \
            warnings.catch_warnings():
        warnings.filterwarnings("ignore", message="Unable to import Axes3D")
        from matplotlib import figure  # noqa: F401
        from matplotlib.backends import backend_agg  # noqa: F401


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
