"""Every dependency key of package.xml resolves with rosdep on ROS 2 Jazzy (Ubuntu
noble), judged against rosdistro itself: ``test/data/rosdep_jazzy_extract.yaml``
holds the rosdistro entries of our keys, copied verbatim from a named rosdistro
commit by ``test/data/make_rosdep_extract.py``. A key that is not in rosdistro is
not in the extract, so adding one to package.xml fails here until it is checked
against rosdistro (then regenerate the extract)."""

from __future__ import annotations

import re
from pathlib import Path

import yaml
from catkin_pkg.package import parse_package

REPO = Path(__file__).resolve().parent.parent
EXTRACT = REPO / "test" / "data" / "rosdep_jazzy_extract.yaml"


def resolves(entry: object, os_name: str, codename: str) -> bool:
    """rosdep's rule for one rosdep entry on ``os_name:codename``: a package list,
    an installer entry (``pip: {packages: ...}``) or a per-release map whose
    ``codename`` (else ``'*'``) entry is not null."""
    if not isinstance(entry, dict) or os_name not in entry:
        return False
    rule = entry[os_name]
    if isinstance(rule, list):
        return bool(rule)
    if not isinstance(rule, dict):
        return False
    if codename in rule or "*" in rule:
        rule = rule[codename] if codename in rule else rule["*"]
        if rule is None:
            return False
        if isinstance(rule, list):
            return bool(rule)
    installers = {"apt", "pip", "source"}
    return isinstance(rule, dict) and any(
        isinstance(rule.get(i), dict) and rule[i].get("packages") for i in installers)


def dependency_keys() -> set[str]:
    pkg = parse_package(str(REPO / "package.xml"))
    return {d.name for d in pkg.buildtool_depends + pkg.build_depends + pkg.exec_depends
            + pkg.test_depends + pkg.build_export_depends + pkg.doc_depends}


def test_every_package_xml_key_resolves_on_jazzy():
    extract = yaml.safe_load(EXTRACT.read_text())
    assert re.fullmatch(r"[0-9a-f]{40}", extract["rosdistro_commit"])
    assert extract["rosdistro_commit"] in EXTRACT.read_text().splitlines()[0]
    noble = "noble" in extract["release_platforms"]["ubuntu"]
    assert noble  # Jazzy's Tier-1 platform
    released = {p for repo in extract["jazzy_repositories"].values() for p in repo["packages"]}
    rules = {k: v for f in extract["rosdep"].values() for k, v in f.items()}
    keys = dependency_keys()
    assert {"rclpy", "python3-numpy", "python3-can", "python3-pytest"} <= keys
    unresolved = sorted(k for k in keys
                        if k not in released and not resolves(rules.get(k), "ubuntu", "noble"))
    assert unresolved == [], f"keys rosdep cannot resolve on Jazzy: {unresolved}"


def test_the_resolver_applies_rosdeps_rules():
    assert resolves({"ubuntu": ["python3-can"]}, "ubuntu", "noble")
    assert resolves({"ubuntu": {"*": ["python3-rich"], "focal": None}}, "ubuntu", "noble")
    assert resolves({"ubuntu": {"pip": {"packages": ["cantools"]}}}, "ubuntu", "noble")
    assert not resolves({"ubuntu": {"*": ["x"], "noble": None}}, "ubuntu", "noble")
    assert not resolves({"ubuntu": {"jammy": ["x"]}}, "ubuntu", "noble")
    assert not resolves({"debian": ["x"]}, "ubuntu", "noble")
    assert not resolves(None, "ubuntu", "noble")   # not a rosdistro key at all
    assert not resolves({"ubuntu": []}, "ubuntu", "noble")


def test_package_xml_has_no_build_type_as_a_dependency():
    # ament_python is the build type (the <export>), not a rosdep key
    pkg = parse_package(str(REPO / "package.xml"))
    assert "ament_python" not in dependency_keys()
    assert [e.content for e in pkg.exports if e.tagname == "build_type"] == ["ament_python"]
