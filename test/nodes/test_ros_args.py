"""The command-line checks run before rcl parses the arguments (rcl's refusal has no public
exception type and names neither the rule nor the file): each is one ParamError naming it."""

from __future__ import annotations

import pytest

from seca_ros.errors import ParamError
from seca_ros.nodes.common import check_ros_args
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
    ("observer:\n  gains: 1\n", "'observer' has no ros__parameters"),
    ("/**:\n  ros__parameters: 3\n", "'/**' has no ros__parameters"),
])
def test_params_file_of_the_wrong_shape_names_the_file(tmp_path, text, why):
    path = tmp_path / "p.yaml"
    path.write_text(text)
    with pytest.raises(ParamError) as err:
        check_ros_args(["--ros-args", "--params-file", str(path)])
    assert str(path) in str(err.value) and why in str(err.value)


def test_good_arguments_pass():
    check_ros_args(["--ros-args", "-r", "__ns:=/rig2", "-p", "x:=1",
                    "--params-file", str(default_params_file()), "--", "other"])
    check_ros_args(["plain", "-r", "not-a-ros-arg"])       # outside --ros-args: not ours
