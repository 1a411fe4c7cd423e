"""The compiled CSV formatter: 15 significant digits, positional where short,
empty for NaN, and parsed back by Python's float() to within 1e-14."""

from __future__ import annotations

import numpy as np

from seca_ros.report.csv_format import format_rows


def test_known_values():
    row = np.array([[0.0, 1.0, 0.1, -0.00123456789012345678, 199.99999999999997, np.nan,
                     np.inf, -np.inf, 1.5e-6, 1.5e15, 2.499]])
    assert format_rows(row).decode() == ("0,1,0.1,-0.00123456789012346,200,,inf,-inf,1.5e-6,"
                                         "1.5e15,2.499\n")


def test_round_trip_over_the_double_range():
    rng = np.random.default_rng(7)
    data = rng.standard_normal((2000, 6)) * 10.0 ** rng.integers(-300, 300, (2000, 6))
    text = format_rows(data).decode().strip().split("\n")
    back = np.array([[float(v) for v in line.split(",")] for line in text])
    assert back.shape == data.shape
    assert np.max(np.abs(back - data) / np.abs(data)) < 1e-14
