"""Start-up of the command processes: the kernels preloaded by the explicit warm-up are
the ones the command then calls (no second compiled signature); numpy's BLAS runs one
thread unless the user says otherwise. Each case in a fresh interpreter."""

from __future__ import annotations

import json
import subprocess
import sys

import pytest

PROBE = """
import json, sys
from seca_ros.pipeline.kernels import load_kernels
load_kernels()
from seca_ros.estimation.bank import bank_run
from seca_ros.report.csv_format import _format_block
before = (len(bank_run.signatures), len(_format_block.signatures))
import numpy as np
from pathlib import Path
from seca_ros.estimation.bank import EstimatorBank
from seca_ros.params import load_params
from seca_ros.report.csv_format import write_columns
n = 20_000
EstimatorBank(load_params()).run_batch(np.arange(n, dtype=np.int64) * 1_000_000,
                                       np.zeros(n), np.zeros(n), np.zeros(n))
write_columns(Path(sys.argv[1]), "a,b\\n", np.zeros((2, n)))
out = {"signatures": [before, (len(bank_run.signatures), len(_format_block.signatures))]}
print(json.dumps(out))
"""


def test_preloaded_kernels_are_the_ones_the_command_calls(tmp_path):
    """One compiled signature each, before and after real work: the warm-up loads what
    the command then calls, not a second specialisation."""
    r = subprocess.run([sys.executable, "-c", PROBE, str(tmp_path / "x.csv")],
                       capture_output=True, text=True, timeout=120)
    assert r.returncode == 0, r.stderr
    out = json.loads(r.stdout.strip().splitlines()[-1])
    assert out["signatures"] == [[1, 1], [1, 1]]


@pytest.mark.parametrize("preset, expected", [(None, "1"), ("3", "3")])
def test_commands_run_numpy_with_single_threaded_blas_unless_told(tmp_path, preset, expected):
    import os

    code = """
import os, sys
from seca_ros import cli
code = cli.main(["reindex", sys.argv[1]])       # bad input: one line, exit status 2
import numpy                                     # imported by the command, or now
print(code, os.environ["OPENBLAS_NUM_THREADS"], "numpy" in sys.modules)
"""
    env = {k: v for k, v in os.environ.items() if k != "OPENBLAS_NUM_THREADS"}
    if preset is not None:
        env["OPENBLAS_NUM_THREADS"] = preset
    r = subprocess.run([sys.executable, "-c", code, str(tmp_path / "no_such_bag")],
                       capture_output=True, text=True, timeout=120, env=env)
    assert r.returncode == 0, r.stderr
    assert r.stdout.split() == ["2", expected, "True"]
