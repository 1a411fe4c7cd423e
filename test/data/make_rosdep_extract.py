"""Regenerate ``rosdep_jazzy_extract.yaml`` from a checkout of ros/rosdistro:

    python test/data/make_rosdep_extract.py /path/to/rosdistro > test/data/rosdep_jazzy_extract.yaml

It copies, verbatim, the rosdistro entries of every dependency key of package.xml
(``rosdep/base.yaml``, ``rosdep/python.yaml``) and the Jazzy release entries of the
repositories that release our ROS dependencies (``jazzy/distribution.yaml``). A key
found in neither is left out, so ``test_rosdep_keys.py`` fails on it."""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path

import yaml
from catkin_pkg.package import parse_package

REPO = Path(__file__).resolve().parents[2]


def main(rosdistro: str) -> None:
    def show(path: str) -> dict:
        text = subprocess.run(["git", "-C", rosdistro, "show", f"HEAD:{path}"],
                              capture_output=True, text=True, check=True).stdout
        return yaml.safe_load(text)

    commit = subprocess.run(["git", "-C", rosdistro, "rev-parse", "HEAD"], capture_output=True,
                            text=True, check=True).stdout.strip()
    pkg = parse_package(str(REPO / "package.xml"))
    keys = sorted({d.name for d in pkg.buildtool_depends + pkg.build_depends + pkg.exec_depends
                   + pkg.test_depends + pkg.build_export_depends + pkg.doc_depends})
    base, python = show("rosdep/base.yaml"), show("rosdep/python.yaml")
    dist = show("jazzy/distribution.yaml")
    released = {}
    for repo, entry in dist["repositories"].items():
        release = entry.get("release")
        if not release:
            continue
        packages = release.get("packages", [repo])
        if set(packages) & set(keys):
            released[repo] = {"packages": packages, "version": release.get("version")}
    rosdep = {f: {k: src[k] for k in keys if k in src}
              for f, src in (("rosdep/base.yaml", base), ("rosdep/python.yaml", python))}
    print(f"# Extract of the ros/rosdistro repository at commit {commit}:\n"
          f"# the entries of package.xml's dependency keys, copied verbatim by\n"
          f"# test/data/make_rosdep_extract.py (regenerate it after changing package.xml).")
    print(yaml.safe_dump({"rosdistro_commit": commit,
                          "release_platforms": dist["release_platforms"],
                          "rosdep": rosdep, "jazzy_repositories": released},
                         sort_keys=True, default_flow_style=False))


if __name__ == "__main__":
    main(sys.argv[1])
