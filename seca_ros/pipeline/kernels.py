"""Explicit warm-up of the compiled kernels, called by the command that needs them."""

from __future__ import annotations

import numpy as np

from seca_ros.estimation.bank import EstimatorBank
from seca_ros.params import load_params
from seca_ros.report.csv_format import format_rows


def load_kernels(csv: bool = True) -> None:
    """Load the estimators' compiled loop (and the CSV formatter's) from numba's cache
    now: the first call of each costs 0.1-0.2 s. ``seca analyze`` calls this while its
    child still reads the bag, time it would otherwise spend waiting. One sample with the
    shipped parameters: the compiled signatures do not depend on their values."""
    one = np.zeros(1)
    EstimatorBank(load_params()).run_batch(np.zeros(1, np.int64), one, one, one)
    if csv:
        format_rows(np.zeros((1, 2)))
