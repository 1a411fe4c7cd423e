"""The command-line checks run before rcl parses the arguments (rcl's refusal has no public
exception type and names neither the rule nor the file): each is one ParamError naming it."""

from __future__ import annotations

import subprocess
import sys

import pytest

from seca_ros.errors import ParamError
from seca_ros.nodes.arguments import check_ros_args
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
