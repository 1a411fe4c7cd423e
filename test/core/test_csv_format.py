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


def _expected(digits: str, e: int, negative: bool) -> str:
    """The text of the value d.ddd × 10**e (``digits`` its significant digits), by the
    rules of the module's docstring, built from the decimal digits, not from a float."""
    digits = digits.rstrip("0") or "0"
    if 0 <= e < 15:
        text = digits[:e + 1].ljust(e + 1, "0") + ("." + digits[e + 1:] if digits[e + 1:] else "")
    elif -5 <= e < 0:
        text = "0." + "0" * (-e - 1) + digits
    else:
        text = digits[0] + ("." + digits[1:] if digits[1:] else "") + f"e{e}"
    return ("-" if negative else "") + text


def test_every_form_at_every_length_beside_its_neighbours():
    """Short and full mantissas at each exponent around the positional/scientific
    switches and at the ends of the range, values of every length next to each other
    in a row, with NaN, zero and inf between them."""
    mantissas = ["1", "25", "12345", "1000000000001", "123456789012345", "999999999999999"]
    rows, expected = [], []
    for e in range(-9, 19):
        for negative in (False, True):
            values, texts = [], []
            for m in mantissas:
                x = float(f"{'-' if negative else ''}{m[0]}.{m[1:] or '0'}e{e}")
                values.append(x)
                texts.append(_expected(m, e, negative))
            values += [np.nan, 0.0, -np.inf, float(f"7e{-e}"), -2.5e-301, 1e307]
            texts += ["", "0", "-inf", _expected("7", -e, False), "-2.5e-301", "1e307"]
            rows.append(values)
            expected.append(",".join(texts))
    assert format_rows(np.array(rows)).decode().split("\n")[:-1] == expected
