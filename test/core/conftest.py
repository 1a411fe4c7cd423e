"""Fixtures of the core tests."""

from __future__ import annotations

import pytest

from seca_ros.params import load_params
from seca_ros.scenario.rig import run_scenario
from seca_ros.scenario.scenarios import SHORT_NAMES, get_scenario


@pytest.fixture(scope="session")
def scenario_runs():
    """{name: (scenario, simulated run)} of every short named scenario, simulated once
    for the whole session (the fused estimator's and the σ band's tests read the same
    runs; nothing writes to them)."""
    params = load_params()
    out = {}
    for name in SHORT_NAMES:
        sc = get_scenario(name, params)
        out[name] = (sc, run_scenario(sc))
    return out
