"""The launch files of ``launch/`` (installed to ``share/seca_ros/launch``).

``launch`` and ``launch_ros`` are not on PyPI, so they are never a dependency of
this project: the files are checked structurally here, always, by parsing them with
``ast`` (the arguments of INTERFACES.md, the executables and node names, the
parameter files, the parameters each node is given, the shutdown when the plant or
the replay ends). Where ``launch_ros`` is importable, ``seca_hil.launch.py`` also
runs for real over a colcon install and must end by itself with a closed bag."""

from __future__ import annotations

import ast
import importlib
import importlib.util
import os
import shutil
import subprocess
import sys
from pathlib import Path

import pytest

REPO = Path(__file__).resolve().parent.parent
LAUNCH = REPO / "launch"
COMMON_ARGS = {"output", "namespace", "use_sim_time", "params_file", "live_view", "live_port",
               "calibration_file"}
EXPECTED = {
    "seca_hil.launch.py": (COMMON_ARGS | {"scenario"},
                           {"plant_sim", "observer", "recorder"}, "plant_sim"),
    "seca_rig.launch.py": (COMMON_ARGS | {"interface", "channel"},
                           {"can_bridge", "observer", "recorder"}, None),
    "seca_replay.launch.py": (COMMON_ARGS | {"bag"},
                              {"replay", "observer", "recorder"}, "replay"),
}
LIVE_VIEW = "seca_live_view.launch.py"  # the live view, included by the three


def call_name(node: ast.AST) -> str | None:
    if isinstance(node, ast.Call):
        f = node.func
        return f.id if isinstance(f, ast.Name) else f.attr if isinstance(f, ast.Attribute) else None
    return None


def kwargs(call: ast.Call) -> dict[str, ast.AST]:
    return {k.arg: k.value for k in call.keywords if k.arg}


def calls(tree: ast.AST, name: str) -> list[ast.Call]:
    return [n for n in ast.walk(tree) if call_name(n) == name]


def strings(node: ast.AST) -> list[str]:
    return [n.value for n in ast.walk(node) if isinstance(n, ast.Constant)
            and isinstance(n.value, str)]


def assignments(tree: ast.AST) -> dict[str, ast.AST]:
    """``name = value`` of the launch file (single targets)."""
    return {n.targets[0].id: n.value for n in ast.walk(tree)
            if isinstance(n, ast.Assign) and isinstance(n.targets[0], ast.Name)}


def resolve(node: ast.AST, names: dict[str, ast.AST]) -> ast.AST:
    while isinstance(node, ast.Name) and node.id in names:
        node = names[node.id]
    return node


def nodes_by_variable(tree: ast.AST) -> dict[str, ast.Call]:
    """``var = Node(...)`` assignments of the launch file."""
    out = {}
    for n in ast.walk(tree):
        if isinstance(n, ast.Assign) and call_name(n.value) == "Node":
            out[n.targets[0].id] = n.value
    return out


def console_scripts() -> set[str]:
    tree = ast.parse((REPO / "setup.py").read_text())
    (setup,) = calls(tree, "setup")
    entry = ast.literal_eval(kwargs(setup)["entry_points"])
    return {s.split("=")[0].strip() for s in entry["console_scripts"]}


def node_param_keys(call: ast.Call) -> tuple[list[ast.AST], set[str]]:
    """(items of ``parameters=[...]``, keys of its dict literals)."""
    params = kwargs(call)["parameters"]
    assert isinstance(params, ast.List)
    keys = {k.value for item in params.elts if isinstance(item, ast.Dict) for k in item.keys}
    return params.elts, keys


def known_parameters(executable: str) -> set[str]:
    """Parameters the node declares: its own configuration dataclass (the node class's
    ``Config``, a field's ``ros_name`` renaming it) and rclpy's use_sim_time; the core
    groups come from the params file."""
    import dataclasses

    module = importlib.import_module(f"seca_ros.nodes.{executable}")
    configs = [obj.Config for obj in vars(module).values()
               if isinstance(obj, type) and getattr(obj, "Config", None) is not None
               and obj.__module__ == module.__name__]
    assert configs, executable
    return {f.metadata.get("ros_name", f.name) for f in dataclasses.fields(configs[0])} | {
        "use_sim_time"}


@pytest.mark.parametrize("name", sorted(EXPECTED))
def test_launch_file_structure(name):
    args_expected, executables_expected, ends_with = EXPECTED[name]
    path = LAUNCH / name
    tree = ast.parse(path.read_text(), filename=str(path))
    assert any(isinstance(n, ast.FunctionDef) and n.name == "generate_launch_description"
               for n in tree.body)

    declared = {}
    for call in calls(tree, "DeclareLaunchArgument"):
        arg = call.args[0].value
        declared[arg] = kwargs(call).get("default_value")
        assert "description" in kwargs(call), arg
    assert set(declared) == args_expected
    assert ast.literal_eval(declared["namespace"]) == "seca"
    assert ast.literal_eval(declared["use_sim_time"]) == "false"
    # params_file defaults to the installed config/seca_params.yaml
    assert strings(declared["params_file"])[-2:] == ["config", "seca_params.yaml"] or \
        "seca_params.yaml" in strings(declared["params_file"])
    # every argument is used somewhere
    used = {c.args[0].value for c in calls(tree, "LaunchConfiguration")}
    assert used == set(declared), set(declared) ^ used

    nodes = nodes_by_variable(tree)
    names = assignments(tree)
    scripts = console_scripts()
    executables = set()
    for call in nodes.values():
        kw = kwargs(call)
        assert ast.literal_eval(kw["package"]) == "seca_ros"
        exe = ast.literal_eval(kw["executable"])
        assert exe in scripts, exe
        assert ast.literal_eval(kw["name"]) == exe    # node names as INTERFACES.md's
        namespace = resolve(kw["namespace"], names)
        assert call_name(namespace) == "LaunchConfiguration"
        assert namespace.args[0].value == "namespace"
        executables.add(exe)
        items, keys = node_param_keys(call)
        unknown = keys - known_parameters(exe)
        assert not unknown, f"{name}: {exe} is given undeclared parameters {unknown}"
        if exe != "replay":  # the replay takes no core parameters
            first = resolve(items[0], names)
            assert call_name(first) == "LaunchConfiguration" and first.args[0].value == \
                "params_file", exe
        for file in [s for s in strings(ast.List(elts=items)) if s.endswith(".yaml")]:
            assert (REPO / "config" / file).is_file(), file
    assert executables == executables_expected
    # the live view runs only with live_view:=true, on live_port, following use_sim_time:
    # the one live-view launch file, included
    assert ast.literal_eval(declared["live_view"]) == "false"
    assert ast.literal_eval(declared["live_port"]) == "8765"
    for call in nodes.values():
        assert kwargs(call).get("condition") is None
    (include,) = calls(tree, "IncludeLaunchDescription")
    assert strings(include.args[0]) == ["/" + LIVE_VIEW]     # beside the including file
    assert "ThisLaunchFileDir" in ast.unparse(include.args[0])
    condition = kwargs(include)["condition"]
    assert call_name(condition) == "IfCondition"
    (arg,) = condition.args
    assert call_name(arg) == "LaunchConfiguration" and arg.args[0].value == "live_view"
    given = kwargs(include)["launch_arguments"]
    assert isinstance(given, ast.Call) and isinstance(given.func.value, ast.Dict)
    passed = {k.value: resolve(v, names)
              for k, v in zip(given.func.value.keys, given.func.value.values, strict=True)}
    assert set(passed) == {"namespace", "params_file", "use_sim_time", "live_port"}
    for key, value in passed.items():     # each the including file's argument of that name
        assert call_name(value) == "LaunchConfiguration" and value.args[0].value == key

    handlers = calls(tree, "OnProcessExit")
    if ends_with is None:
        assert handlers == []  # a rig runs until Ctrl-C
        return
    (handler,) = handlers
    target = kwargs(handler)["target_action"]
    assert isinstance(target, ast.Name)
    assert ast.literal_eval(kwargs(nodes[target.id])["executable"]) == ends_with
    on_exit = kwargs(handler)["on_exit"]
    # a Shutdown, at once or after a drain delay
    assert [call_name(e) for e in ast.walk(on_exit) if call_name(e)] in (
        ["Shutdown"], ["TimerAction", "Shutdown"])
    assert calls(tree, "RegisterEventHandler")


def test_hil_plant_exits_at_the_end_and_waits_for_both_subscribers():
    tree = ast.parse((LAUNCH / "seca_hil.launch.py").read_text())
    plant = next(c for c in nodes_by_variable(tree).values()
                 if ast.literal_eval(kwargs(c)["executable"]) == "plant_sim")
    items, _ = node_param_keys(plant)
    overrides = next(i for i in items if isinstance(i, ast.Dict))
    values = {k.value: v for k, v in zip(overrides.keys, overrides.values, strict=True)}
    assert ast.literal_eval(values["at_end"]) == "exit"      # else the launch never ends
    assert ast.literal_eval(values["min_subscribers"]) == 2  # observer + recorder


def test_setup_installs_the_launch_files():
    tree = ast.parse((REPO / "setup.py").read_text())
    text = ast.unparse(tree)
    assert "share/{PACKAGE}/launch" in text and "launch/*.launch.py" in text
    assert sorted(p.name for p in LAUNCH.glob("*.launch.py")) == sorted([*EXPECTED, LIVE_VIEW])


def test_live_view_launch_file():
    """One live_view node, at the rig's own CPU priority, on live_port, following
    use_sim_time, in the namespace and with the params file it is given."""
    tree = ast.parse((LAUNCH / LIVE_VIEW).read_text())
    declared = {c.args[0].value: kwargs(c) for c in calls(tree, "DeclareLaunchArgument")}
    assert set(declared) == {"namespace", "use_sim_time", "params_file", "live_port"}
    assert all("description" in kw for kw in declared.values())
    assert ast.literal_eval(declared["namespace"]["default_value"]) == "seca"
    assert ast.literal_eval(declared["live_port"]["default_value"]) == "8765"
    assert {c.args[0].value for c in calls(tree, "LaunchConfiguration")} == set(declared)
    (call,) = nodes_by_variable(tree).values()
    kw = kwargs(call)
    assert ast.literal_eval(kw["executable"]) == ast.literal_eval(kw["name"]) == "live_view"
    assert "live_view" in console_scripts()
    assert "prefix" not in kw         # not niced: a starved relay costs the rig (docs)
    assert "condition" not in kw      # the including file decides (live_view:=true)
    items, keys = node_param_keys(call)
    assert keys == {"port", "use_sim_time"} and keys <= known_parameters("live_view")
    assert call_name(items[0]) == "LaunchConfiguration" and items[0].args[0].value == \
        "params_file"
    port = next(v for item in items if isinstance(item, ast.Dict)
                for k, v in zip(item.keys, item.values, strict=True) if k.value == "port")
    assert "live_port" in strings(port) and "int" in ast.unparse(port)


HAVE_LAUNCH_ROS = importlib.util.find_spec("launch_ros") is not None

RUN_HIL = """
import sys
import launch
from launch.actions import IncludeLaunchDescription
from launch.launch_description_sources import PythonLaunchDescriptionSource
ls = launch.LaunchService()
ls.include_launch_description(IncludeLaunchDescription(
    PythonLaunchDescriptionSource(sys.argv[1]),
    launch_arguments={"scenario": "nominal", "output": sys.argv[2],
                      "namespace": "hil1"}.items()))
sys.exit(ls.run())
"""


@pytest.mark.ros
@pytest.mark.skipif(not HAVE_LAUNCH_ROS, reason="launch_ros is not installed (not on PyPI)")
def test_hil_launch_runs_to_the_end_and_closes_the_bag(ros_env, tmp_path):
    from test_packaging import IGNORE, sourced_env  # test/ is on sys.path under pytest

    ws = tmp_path / "ws"
    shutil.copytree(REPO, ws / "src" / "seca_ros", ignore=IGNORE, symlinks=False)
    env = dict(ros_env)
    env["PATH"] = str(Path(sys.executable).parent) + os.pathsep + env.get("PATH", "")
    env.pop("AMENT_PREFIX_PATH", None)
    env.pop("PYTHONPATH", None)
    built = subprocess.run(["colcon", "build", "--packages-select", "seca_ros"], cwd=ws, env=env,
                           capture_output=True, text=True, timeout=240)
    assert built.returncode == 0, built.stdout + built.stderr
    senv = sourced_env(ws / "install" / "setup.bash", env)
    # the installed seca_ros first, then launch and the rest from where this interpreter
    # found them (never this source tree: the installed copy is under test)
    here = [p for p in sys.path if p and Path(p).resolve() != REPO]
    senv["PYTHONPATH"] = os.pathsep.join([senv.get("PYTHONPATH", ""), *here])
    share = ws / "install" / "seca_ros" / "share" / "seca_ros"
    bag = tmp_path / "hil_bag"
    run = subprocess.run([sys.executable, "-c", RUN_HIL, str(share / "launch" /
                          "seca_hil.launch.py"), str(bag)], cwd=tmp_path, env=senv,
                         capture_output=True, text=True, timeout=180)
    log = run.stdout + run.stderr
    assert run.returncode == 0, log[-3000:]
    assert "Traceback" not in log, log[-3000:]
    from seca_ros.io.bag import BagReader

    with BagReader(bag) as reader:
        counts = {t: i.count for t, i in reader.topics.items()}
    n = 2500  # the nominal scenario: 2.5 s at 1 kHz
    assert counts["/hil1/motor/state"] == n, counts
    assert counts["/hil1/truth/clutch"] == n, counts
    assert counts["/hil1/rise/load_torque"] >= n - 5, counts
