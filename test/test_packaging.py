"""The ROS package: ``colcon build`` of a copy of the source into a temporary
workspace, then what a ROS user relies on: ``colcon list`` sees an ament_python
package, the sourced install is found by ament_index with its share files, the
five executables sit in ``lib/seca_ros`` and one runs as ``ros2 run`` would start
it (``--ros-args --params-file``), is reached over DDS and stops on SIGINT."""

from __future__ import annotations

import json
import os
import shutil
import signal
import subprocess
import sys
from pathlib import Path

from seca_ros.nodes.diagnostics import status_name

REPO = Path(__file__).resolve().parent.parent
PROBE = REPO / "test" / "nodes" / "seca_probe.py"
EXECUTABLES = ("plant_sim", "observer", "recorder", "replay", "can_bridge", "live_view")
IGNORE = shutil.ignore_patterns(".git", ".venv", "build", "install", "log", "out", "test",
                                "bench", "*.egg-info", "__pycache__", ".pytest_cache",
                                ".ruff_cache", "*.nbi", "*.nbc")


def sourced_env(setup: Path, base: dict[str, str]) -> dict[str, str]:
    """The environment after ``source install/setup.bash``, as a ROS user's shell has it."""
    out = subprocess.run(["bash", "-c", f'source "{setup}" && env -0'], env=base,
                         capture_output=True, timeout=60, check=True).stdout
    return dict(item.split("=", 1) for item in out.decode().split("\0") if "=" in item)


def test_colcon_build_install_and_ros2_run(ros_env, tmp_path):
    ws = tmp_path / "ws"
    shutil.copytree(REPO, ws / "src" / "seca_ros", ignore=IGNORE, symlinks=False)
    env = dict(ros_env)
    env["PATH"] = str(Path(sys.executable).parent) + os.pathsep + env.get("PATH", "")
    env.pop("AMENT_PREFIX_PATH", None)
    env.pop("PYTHONPATH", None)

    listed = subprocess.run(["colcon", "list"], cwd=ws, env=env, capture_output=True,
                            text=True, timeout=60)
    assert listed.returncode == 0, listed.stderr
    assert "seca_ros" in listed.stdout and "(ros.ament_python)" in listed.stdout, listed.stdout

    built = subprocess.run(["colcon", "build", "--packages-select", "seca_ros"], cwd=ws, env=env,
                           capture_output=True, text=True, timeout=240)
    assert built.returncode == 0, built.stdout + built.stderr
    prefix = ws / "install" / "seca_ros"
    for name in EXECUTABLES:
        exe = prefix / "lib" / "seca_ros" / name
        assert exe.is_file() and os.access(exe, os.X_OK), exe

    senv = sourced_env(ws / "install" / "setup.bash", env)
    assert str(prefix) in senv.get("AMENT_PREFIX_PATH", "").split(os.pathsep)
    code = ("import json, seca_ros\n"
            "from ament_index_python.packages import get_package_share_directory as s\n"
            "print(json.dumps({'share': s('seca_ros'), 'module': seca_ros.__file__}))\n")
    found = subprocess.run([sys.executable, "-c", code], cwd=tmp_path, env=senv,
                           capture_output=True, text=True, timeout=60)
    assert found.returncode == 0, found.stderr
    info = json.loads(found.stdout)
    share = Path(info["share"])
    assert share == prefix / "share" / "seca_ros"
    assert Path(info["module"]).resolve().is_relative_to(prefix.resolve())  # the installed copy
    for rel in ("package.xml", "config/seca_params.yaml", "config/seca_motor.dbc",
                "launch/seca_hil.launch.py", "launch/seca_rig.launch.py",
                "launch/seca_replay.launch.py", "launch/seca_live_view.launch.py"):
        assert (share / rel).is_file(), rel

    # as `ros2 run seca_ros observer --ros-args --params-file ...` starts it
    out = tmp_path / "probe.json"
    node = subprocess.Popen([str(prefix / "lib" / "seca_ros" / "observer"), "--ros-args",
                             "--params-file", str(share / "config" / "seca_params.yaml"),
                             "-p", "diagnostics_period_s:=0.25"],
                            cwd=tmp_path, env=senv, stdout=subprocess.PIPE,
                            stderr=subprocess.STDOUT, text=True)
    try:
        probe = subprocess.run([sys.executable, str(PROBE), "--topics", "", "--out", str(out),
                                "--until-diag", status_name("observer"), "--timeout", "30"],
                               env=senv, capture_output=True, text=True, timeout=60)
        assert probe.returncode == 0, probe.stderr
        diag = json.loads(out.read_text())["diag"]
        assert status_name("observer") in diag, diag                 # reached over DDS
        assert "gamma0=100.0" in diag[status_name("observer")]["last"]["gains"]
        assert node.poll() is None
        node.send_signal(signal.SIGINT)
        assert node.wait(15) == 0
        assert "Traceback" not in node.stdout.read()
    finally:
        if node.poll() is None:
            node.kill()
            node.wait(10)


def _pins(path: Path) -> dict[str, str]:
    out = {}
    for line in path.read_text().splitlines():
        line = line.split("#", 1)[0].strip()
        if "==" in line and not line.startswith("-"):
            name, version = line.split("==", 1)
            out[name.split("[")[0].lower().replace("_", "-")] = version.strip()
    return out


def test_kilted_environment_is_jazzys_outside_ros():
    """`make test-kilted` installs requirements*.txt without their ros-jazzy-* lines
    next to requirements-kilted.txt: every direct non-ROS pin must resolve to the same
    version in the Kilted environment as in the Jazzy one."""
    direct = {**_pins(REPO / "requirements.txt"), **_pins(REPO / "requirements-dev.txt")}
    direct = {n: v for n, v in direct.items() if not n.startswith(("ros-", "colcon-"))}
    kilted = _pins(REPO / "constraints-kilted.txt")
    jazzy = _pins(REPO / "constraints.txt")
    assert len(direct) >= 15
    for name, version in direct.items():
        assert kilted.get(name) == version == jazzy.get(name), name
    rosk = _pins(REPO / "requirements-kilted.txt")
    assert rosk and all(n.startswith("ros-kilted-") for n in rosk)
    assert all(kilted[n] == v for n, v in rosk.items())
    # and the same ROS packages as on Jazzy
    assert {n.removeprefix("ros-kilted-") for n in rosk} == {
        n.removeprefix("ros-jazzy-") for n in _pins(REPO / "requirements.txt")
        if n.startswith("ros-jazzy-")}
