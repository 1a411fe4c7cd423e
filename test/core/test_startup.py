"""Start-up of the command processes: numba loads without the BLAS probe and the coverage
hook, which stay usable afterwards, and a coverage run already going keeps its hook;
the kernels preloaded at start-up are the ones the command then calls (no second
compiled signature). Each case in a fresh interpreter: the import order is the point."""

from __future__ import annotations

import json
import subprocess
import sys

import pytest

PROBE = """
import json, sys
{before}
from seca_ros.commands.startup import load_kernels, load_numba
load_numba()
import numba.misc.coverage_support as cs
import numba.np.arraymath as am
out = {{"blas": am._HAVE_BLAS, "coverage_hook": cs.coverage_available,
        "coverage_loaded": "coverage" in sys.modules,
        "linalg_loaded": "scipy.linalg" in sys.modules}}
import scipy.linalg, coverage  # both importable as usual afterwards
out["linalg_after"] = hasattr(scipy.linalg, "solve")
out["coverage_after"] = hasattr(coverage, "Coverage")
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
out["signatures"] = [before, (len(bank_run.signatures), len(_format_block.signatures))]
print(json.dumps(out))
"""


def _probe(tmp_path, before: str = "") -> dict:
    r = subprocess.run([sys.executable, "-c", PROBE.format(before=before),
                        str(tmp_path / "x.csv")], capture_output=True, text=True, timeout=120)
    assert r.returncode == 0, r.stderr
    return json.loads(r.stdout.strip().splitlines()[-1])


def test_numba_starts_without_blas_probe_and_coverage_hook(tmp_path):
    out = _probe(tmp_path)
    assert out["blas"] is False and out["linalg_loaded"] is False
    assert out["coverage_hook"] is False and out["coverage_loaded"] is False
    assert out["linalg_after"] and out["coverage_after"]
    # the preloaded signatures are the ones used: one each, before and after real work
    assert out["signatures"] == [[1, 1], [1, 1]]


def test_a_coverage_run_in_progress_keeps_numbas_hook(tmp_path):
    pytest.importorskip("coverage")
    out = _probe(tmp_path, before="import coverage")
    assert out["coverage_hook"] is True


def test_figure_process_imports_matplotlib_without_3d_and_renders(tmp_path):
    code = """
import sys, warnings
warnings.simplefilter("error")            # the hidden projection must not warn
from seca_ros.commands.startup import load_matplotlib
load_matplotlib()
assert not any(m.startswith("mpl_toolkits.mplot3d") for m in sys.modules)
from matplotlib.figure import Figure
from matplotlib.backends.backend_agg import FigureCanvasAgg
fig = Figure(); FigureCanvasAgg(fig); fig.subplots(1, 2)[0].plot([0, 1], [1, 0])
fig.savefig(sys.argv[1])
import mpl_toolkits.mplot3d              # importable as usual afterwards
print("ok")
"""
    r = subprocess.run([sys.executable, "-c", code, str(tmp_path / "f.png")],
                       capture_output=True, text=True, timeout=120)
    assert r.returncode == 0 and r.stdout.strip() == "ok", r.stderr
    assert (tmp_path / "f.png").read_bytes()[:4] == b"\x89PNG"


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
