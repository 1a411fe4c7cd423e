"""A ROS parameter client process (run as a script by the node tests, never imported).

For each ``--node`` (fully qualified name) it waits for the node's parameter
services, then calls ``list_parameters``, ``describe_parameters`` and
``get_parameters`` (rcl_interfaces/srv over DDS, as ``ros2 param`` does) and, with
``--set NODE:NAME=YAML`` (in order), ``set_parameters``; it prints one JSON object:
``{node: {"describe": {name: descriptor}, "values": {name: [type, value]},
"set": [[name, successful, reason], ...]}}``.
"""

from __future__ import annotations

import argparse
import json
import sys
import time

import rclpy
import yaml
from rcl_interfaces.srv import DescribeParameters, GetParameters, ListParameters, SetParameters
from rclpy.parameter import Parameter, parameter_value_to_python


def _call(node, executor, srv_type, name: str, request, timeout: float):
    client = node.create_client(srv_type, name)
    deadline = time.monotonic() + timeout
    while not client.wait_for_service(timeout_sec=0.2):
        if time.monotonic() > deadline:
            raise SystemExit(f"param_client: no service {name}")
    future = client.call_async(request)
    executor.spin_until_future_complete(future, timeout_sec=max(0.1, deadline - time.monotonic()))
    if not future.done():
        raise SystemExit(f"param_client: {name} did not answer")
    return future.result()


def _descriptor(d) -> dict:
    return {
        "name": d.name,
        "type": d.type,
        "description": d.description,
        "read_only": d.read_only,
        "additional_constraints": d.additional_constraints,
        "floating_point_range": [[r.from_value, r.to_value, r.step]
                                 for r in d.floating_point_range],
        "integer_range": [[r.from_value, r.to_value, r.step] for r in d.integer_range],
    }


def _jsonable(value):
    if isinstance(value, float) and value != value:
        return "nan"
    if hasattr(value, "tolist"):
        return value.tolist()
    if isinstance(value, (list, tuple)):
        return list(value)
    return value


def main() -> int:
    ap = argparse.ArgumentParser()
    ap.add_argument("--node", action="append", default=[])
    ap.add_argument("--set", action="append", default=[], help="NODE:NAME=YAML value")
    ap.add_argument("--timeout", type=float, default=30.0)
    args = ap.parse_args()
    rclpy.init()
    node = rclpy.create_node("param_client")
    executor = rclpy.executors.SingleThreadedExecutor()
    executor.add_node(node)
    out: dict[str, dict] = {}
    try:
        for target in args.node:
            names = _call(node, executor, ListParameters, f"{target}/list_parameters",
                          ListParameters.Request(), args.timeout).result.names
            desc = _call(node, executor, DescribeParameters, f"{target}/describe_parameters",
                         DescribeParameters.Request(names=list(names)), args.timeout)
            vals = _call(node, executor, GetParameters, f"{target}/get_parameters",
                         GetParameters.Request(names=list(names)), args.timeout)
            out[target] = {
                "describe": {d.name: _descriptor(d) for d in desc.descriptors},
                "values": {n: [v.type, _jsonable(parameter_value_to_python(v))]
                           for n, v in zip(names, vals.values, strict=True)},
                "set": [],
            }
        for item in args.set:
            target, _, assignment = item.rpartition(":")
            name, _, text = assignment.partition("=")
            value = yaml.safe_load(text)
            msg = Parameter(name, value=value).to_parameter_msg()
            res = _call(node, executor, SetParameters, f"{target}/set_parameters",
                        SetParameters.Request(parameters=[msg]), args.timeout).results[0]
            after = _call(node, executor, GetParameters, f"{target}/get_parameters",
                          GetParameters.Request(names=[name]), args.timeout).values[0]
            out.setdefault(target, {"describe": {}, "values": {}, "set": []})["set"].append(
                [name, res.successful, res.reason, after.type,
                 _jsonable(parameter_value_to_python(after))])
    finally:
        executor.shutdown()
        node.destroy_node()
        rclpy.try_shutdown()
    print(json.dumps(out), flush=True)
    return 0


if __name__ == "__main__":
    sys.exit(main())
