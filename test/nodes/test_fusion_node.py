"""The observer's fused estimator as a real process: the learned kiss point is kept in
``fusion.state_file`` and a restarted observer starts from it (latched on
``fused/kiss_point``, read back by a recorder); a corrupt state file is one line.
"""

from __future__ import annotations

import subprocess
import time

from test_plant_observer import log_of, node_cmd, processes, stop

from seca_ros import topics as T
from seca_ros.estimation.kiss_state import load_kiss_state
from seca_ros.io.bag import BagReader
from seca_ros.io.cdr import decode_point_stamped

KISS_LATE = 1.8e-3     # the kiss_late scenario's plant kiss point [m]


def test_kiss_point_state_file_survives_a_restart(ros_env, tmp_path):
    state = tmp_path / "kiss.yaml"
    with processes(
        ros_env, tmp_path,
        observer=node_cmd("observer", "-p", f"fusion.state_file:={state}"),
        plant=node_cmd("plant_sim", "-p", "scenario:=kiss_late", "-p", "at_end:=exit",
                       "-p", "min_subscribers:=1"),
    ) as procs:
        assert procs["plant"].wait(60) == 0, log_of(tmp_path, "plant")
        assert stop(procs["observer"]) == 0, log_of(tmp_path, "observer")
    learned = load_kiss_state(state)
    assert abs(learned - KISS_LATE) <= 2e-5            # the target, first engagement
    assert "kiss point learned" in log_of(tmp_path, "observer")

    # a restarted observer starts from the file: its latched kiss point, recorded by a
    # recorder that subscribed after it was published
    bag = tmp_path / "bag"
    with processes(
        ros_env, tmp_path,
        observer2=node_cmd("observer", "-p", f"fusion.state_file:={state}"),
    ) as procs:
        time.sleep(2.0)
        rec = subprocess.Popen(node_cmd("recorder", "-p", f"output:={bag}"), env=ros_env,
                               stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, text=True)
        try:
            time.sleep(4.0)
        finally:
            assert stop(rec) == 0, rec.stderr.read() if rec.stderr else ""
        assert stop(procs["observer2"]) == 0, log_of(tmp_path, "observer2")
    reader = BagReader(bag)
    points = [decode_point_stamped(d) for _c, _l, d, _p in reader.messages([T.FUSED_KISS])]
    assert [p.point[0] for p in points] == [learned]
    assert "transient_local" in reader.topics[T.FUSED_KISS].qos
    assert "from" in log_of(tmp_path, "observer2") and str(state) in log_of(tmp_path,
                                                                            "observer2")


def test_corrupt_state_file_is_one_line(ros_env, tmp_path):
    state = tmp_path / "kiss.yaml"
    state.write_text("kiss_point_m: banana\n")
    r = subprocess.run(node_cmd("observer", "-p", f"fusion.state_file:={state}"), env=ros_env,
                       capture_output=True, text=True, timeout=60)
    assert r.returncode == 2, r.stderr
    errors = [ln for ln in r.stderr.splitlines() if "error" in ln.lower()]
    assert len(errors) == 1 and errors[0].startswith("observer: error: fusion.state_file"), \
        r.stderr
    assert "Traceback" not in r.stderr
