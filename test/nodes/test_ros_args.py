"""The command-line checks run before rcl parses the arguments (rcl's refusal has no public
exception type and names neither the rule nor the file): each is one ParamError naming it."""

from __future__ import annotations

import subprocess
import sys

import pytest

from seca_ros.errors import ParamError
from seca_ros.nodes.arguments import check_ros_args, read_ros_args
from seca_ros.params import default_params_file


@pytest.mark.parametrize(("args", "named"), [
    (["--ros-args", "-r", "foo"], "-r foo"),
    (["--ros-args", "-r", ":=bar"], "-r :=bar"),
    (["--ros-args", "--remap", "a:="], "-r a:="),
    (["--ros-args", "-p", "gain"], "-p gain"),
])
def test_bad_rules_are_one_line_naming_the_rule(args, named):
    with pytest.raises(ParamError) as err:
        check_ros_args(args)
    assert named in str(err.value) and "\n" not in str(err.value)


@pytest.mark.parametrize(("text", "why"), [
    ("- 1\n- 2\n", "expected a ROS 2 parameter file"),
    ("{}\n", "expected a ROS 2 parameter file"),
    ("observer:\n  gains: 1\n", "'observer/gains' has no ros__parameters"),
    ("/**:\n  ros__parameters: 3\n", "'/**' has no ros__parameters"),
])
def test_params_file_of_the_wrong_shape_names_the_file(tmp_path, text, why):
    path = tmp_path / "p.yaml"
    path.write_text(text)
    with pytest.raises(ParamError) as err:
        check_ros_args(["--ros-args", "--params-file", str(path)])
    assert str(path) in str(err.value) and why in str(err.value)


def test_nested_namespaces_pass(tmp_path):
    path = tmp_path / "p.yaml"        # rcl's nested form: namespace, then node name
    path.write_text("seca:\n  observer:\n    ros__parameters:\n      x: 1\n")
    check_ros_args(["--ros-args", "--params-file", str(path)])
    path.write_text("seca:\n  observer:\n    gains: 1\n")
    with pytest.raises(ParamError, match="'seca/observer/gains' has no ros__parameters"):
        check_ros_args(["--ros-args", "--params-file", str(path)])


def test_what_only_rcl_refuses_is_one_line_exit_2(ros_env):
    """A log level or a remap rule's syntax is rcl's to refuse: one line, exit 2."""
    for extra in (["--log-level", "bogus"], ["-r", "a:=b:=c"]):
        res = subprocess.run([sys.executable, "-m", "seca_ros.nodes.observer", "--ros-args",
                              "--params-file", str(default_params_file()), *extra],
                             env=ros_env, capture_output=True, text=True, timeout=60)
        assert res.returncode == 2, res.stderr
        # rcl logs its own "[ERROR] [rcl]: ..." line before it refuses; ours is one line
        ours = [ln for ln in res.stderr.strip().splitlines()
                if not (ln.startswith("[ERROR]") and "[rcl]:" in ln)]
        assert len(ours) == 1 and ours[0].startswith("observer: error:"), res.stderr
        assert len(ours[0].encode()) <= 300 and "Traceback" not in res.stderr


def test_good_arguments_pass():
    check_ros_args(["--ros-args", "-r", "__ns:=/rig2", "-p", "x:=1",
                    "--params-file", str(default_params_file()), "--", "other"])
    check_ros_args(["plain", "-r", "not-a-ros-arg"])       # outside --ros-args: not ours


PARAMS = """
/**:
  ros__parameters:
    a: 1
    b: 1
    c: 1
    d: 1
/**/observer:
  ros__parameters:
    b: 2
seca:
  observer:
    ros__parameters:
      c: 3
      nested: {x: 1.0e3, y: 1e300}
/*/observer:
  ros__parameters:
    d: 4
observer:
  ros__parameters:
    a: 99
/seca/recorder:
  ros__parameters:
    a: 77
"""


def test_the_sections_that_apply_are_rcls(tmp_path):
    """Which sections of a params file a node takes, as rcl/rclpy select them: ``/**``,
    ``/**/name``, a nested ``ns: name:``, ``/*/name`` one level; a bare ``name:`` is the
    root namespace only; a section of another node never. Remaps move the name matched."""
    path = tmp_path / "p.yaml"
    path.write_text(PARAMS)
    ros = read_ros_args(["--ros-args", "--params-file", str(path)])
    got = ros.overrides("observer", "/seca")
    assert got == {"a": 1, "b": 2, "c": 3, "d": 4, "nested.x": 1000.0, "nested.y": 1e300}
    assert isinstance(got["nested.y"], float)           # rcl's numbers, not YAML 1.1's
    assert ros.overrides("observer", "/") == {"a": 99, "b": 2, "c": 1, "d": 1}
    assert ros.overrides("recorder", "/seca") == {"a": 77, "b": 1, "c": 1, "d": 1}
    moved = read_ros_args(["--ros-args", "--params-file", str(path), "-r", "__ns:=/rig2"])
    assert moved.overrides("observer", "/seca") == {"a": 1, "b": 2, "c": 1, "d": 4}
    renamed = read_ros_args(["--ros-args", "--params-file", str(path),
                             "-r", "observer:__node:=recorder"])
    assert renamed.overrides("observer", "/seca")["a"] == 77
    assert renamed.overrides("replay", "/seca")["a"] == 1    # the rule names another node


def test_a_p_rule_wins_over_every_file_whatever_its_type(tmp_path):
    """``-p`` over a file's value of another type: the ``-p`` value, which the rule can then
    refuse (rcl merged the two into one variant and rclpy read the file's)."""
    path = tmp_path / "p.yaml"
    path.write_text(PARAMS)
    ros = read_ros_args(["--ros-args", "-p", "b:=abc", "--params-file", str(path),
                         "-p", "observer:c:=true", "-p", "replay:d:=5", "-p", "e:=''"])
    got = ros.overrides("observer", "/seca")
    assert (got["b"], got["c"], got["d"], got["e"]) == ("abc", True, 4, "")
    assert ros.overrides("replay", "/seca")["d"] == 5


def test_settings_are_checked_before_any_node(tmp_path):
    """load_settings: every value through its field's rule (an integer for a double is a
    double), the core groups' keys of ``/**`` accepted by a node without them, an unknown
    key refused by name, the constructor's overrides over the command line."""
    from rclpy.parameter import Parameter

    from seca_ros.nodes.observer import ObserverNode
    from seca_ros.nodes.parameters import load_settings
    from seca_ros.nodes.recorder import RecorderNode

    path = tmp_path / "p.yaml"
    path.write_text("/**:\n  ros__parameters:\n    observer: {gamma0: 120}\n"
                    "    diagnostics_period_s: 2\n")
    argv = ["observer", "--ros-args", "--params-file", str(path), "-p", "process_rate_hz:=500"]
    s = load_settings(ObserverNode, argv)
    assert s.params.observer.gamma0 == 120.0 and isinstance(s.params.observer.gamma0, float)
    assert s.config.process_rate_hz == 500.0 and s.config.diagnostics_period_s == 2.0
    declared = {d.name: d for d in s.declared}
    assert declared["observer.gamma0"].read_only is False         # a run-time gain
    assert declared["process_rate_hz"].read_only is True
    assert s.node_kwargs["cli_args"] == ["--ros-args", "-p", "process_rate_hz:=500"]
    over = load_settings(ObserverNode, argv, parameter_overrides=[
        Parameter("process_rate_hz", value=250.0)])
    assert over.config.process_rate_hz == 250.0
    rec = load_settings(RecorderNode, ["recorder", "--ros-args", "--params-file", str(path),
                                       "-p", f"output:={tmp_path / 'r'}"])
    assert rec.params is None and rec.config.diagnostics_period_s == 2.0
    with pytest.raises(ParamError, match=r"observer\.gamma00: unknown parameter"):
        load_settings(RecorderNode, ["recorder", "--ros-args", "-p", "observer.gamma00:=1"])
    with pytest.raises(ParamError, match="use_sim_time: expected true or false, got 'yes please'"):
        load_settings(RecorderNode, ["recorder", "--ros-args", "-p", "use_sim_time:=yes please"])
    assert not (tmp_path / "r").exists()      # settings open nothing
