"""Imported by the local workers' forkserver before it forks any worker: the analysis
modules and the compiled kernels (loaded from numba's on-disk cache by one tiny run)
are then already in every worker, which starts in milliseconds."""

from __future__ import annotations

import numpy as np

from seca_ros.commands.startup import load_numba

load_numba()   # this process is ours: numba without its BLAS probe (see startup)

from seca_ros.campaign import task  # noqa: E402,F401 - the task function's module
from seca_ros.estimation.bank import EstimatorBank  # noqa: E402
from seca_ros.io import session  # noqa: E402,F401 - the bag reader
from seca_ros.params import load_params  # noqa: E402
from seca_ros.report import metrics  # noqa: E402,F401


def _warm() -> None:
    n = 8
    stamps = np.arange(1, n + 1, dtype=np.int64) * 1_000_000
    zeros = np.zeros(n)
    EstimatorBank(load_params()).run_batch(stamps, zeros, zeros, zeros)
    from seca_ros.report.csv_format import format_rows  # --per-bag writes CSVs

    format_rows(np.zeros((2, 2)))


try:
    _warm()
except Exception:  # noqa: BLE001,S110 - a bad shipped config shows in the task itself, not here
    pass
