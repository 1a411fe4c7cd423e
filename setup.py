"""ament_python package seca_ros: ``colcon build`` installs the executables to
``lib/seca_ros`` (``ros2 run seca_ros <node>``), the ament index marker and
``package.xml`` to ``share``; ``pip install -e .`` gives the same console scripts
in a plain virtual environment."""

from glob import glob
from os.path import isfile

from setuptools import find_packages, setup

PACKAGE = "seca_ros"

setup(
    name=PACKAGE,
    version="0.2.1",
    packages=find_packages(exclude=["test", "test.*", "bench"]),
    data_files=[
        ("share/ament_index/resource_index/packages", [f"resource/{PACKAGE}"]),
        # README.md only where present: a build from a partial tree must not fail on docs
        (f"share/{PACKAGE}", [f for f in ("package.xml", "README.md") if isfile(f)]),
        (f"share/{PACKAGE}/config", sorted(glob("config/*.yaml") + glob("config/*.dbc")
                                           + glob("config/*.json"))),
        (f"share/{PACKAGE}/launch", sorted(glob("launch/*.launch.py"))),
    ],
    install_requires=["setuptools"],
    zip_safe=True,
    maintainer="seca_ros maintainers",
    maintainer_email="seca-ros@example.com",
    description="HIL clutch-torque estimation for a self-energizing clutch actuator (SECA)",
    license="Apache-2.0",
    tests_require=["pytest"],
    entry_points={
        "console_scripts": [
            "plant_sim = seca_ros.nodes.plant_sim:main",
            "observer = seca_ros.nodes.observer:main",
            "recorder = seca_ros.nodes.recorder:main",
            "replay = seca_ros.nodes.replay:main",
            "can_bridge = seca_ros.nodes.can_bridge:main",
            "live_view = seca_ros.nodes.live_view:main",
            "seca = seca_ros.cli:entry",
        ],
    },
)
