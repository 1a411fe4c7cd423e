# Extract of the ros/rosdistro repository at commit 8468e88ccd523427f9131e39d2af0938f1c298b2:
# the entries of package.xml's dependency keys, copied verbatim by
# test/data/make_rosdep_extract.py (regenerate it after changing package.xml).
jazzy_repositories:
  ament_index:
    packages:
    - ament_index_cpp
    - ament_index_python
    version: 1.8.4-1
  common_interfaces:
    packages:
    - actionlib_msgs
    - common_interfaces
    - diagnostic_msgs
    - geometry_msgs
    - nav_msgs
    - sensor_msgs
    - sensor_msgs_py
    - shape_msgs
    - std_msgs
    - std_srvs
    - stereo_msgs
    - trajectory_msgs
    - visualization_msgs
    version: 5.3.8-1
  launch:
    packages:
    - launch
    - launch_pytest
    - launch_testing
    - launch_testing_ament_cmake
    - launch_xml
    - launch_yaml
    version: 3.4.11-1
  launch_ros:
    packages:
    - launch_ros
    - launch_testing_ros
    - ros2launch
    version: 0.26.12-1
  rcl_interfaces:
    packages:
    - action_msgs
    - builtin_interfaces
    - composition_interfaces
    - lifecycle_msgs
    - rcl_interfaces
    - rosgraph_msgs
    - service_msgs
    - statistics_msgs
    - test_msgs
    - type_description_interfaces
    version: 2.0.4-1
  rclpy:
    packages:
    - rclpy
    version: 7.1.11-1
release_platforms:
  debian:
  - bookworm
  rhel:
  - '9'
  ubuntu:
  - noble
rosdep:
  rosdep/base.yaml: {}
  rosdep/python.yaml:
    mcap-ros2-support:
      debian:
        pip:
          packages:
          - mcap-ros2-support
      fedora:
        pip:
          packages:
          - mcap-ros2-support
      gentoo:
        pip:
          packages:
          - mcap-ros2-support
      nixos:
        pip:
          packages:
          - mcap-ros2-support
      osx:
        pip:
          packages:
          - mcap-ros2-support
      ubuntu:
        pip:
          packages:
          - mcap-ros2-support
    python3-can:
      debian:
      - python3-can
      fedora:
      - python3-can
      ubuntu:
        '*':
        - python3-can
    python3-cantools-pip:
      debian:
        pip:
          packages:
          - cantools
      ubuntu:
        pip:
          packages:
          - cantools
    python3-matplotlib:
      alpine:
      - py3-matplotlib
      arch:
      - python-matplotlib
      debian:
      - python3-matplotlib
      fedora:
      - python3-matplotlib
      freebsd:
      - math/py-matplotlib
      gentoo:
      - dev-python/matplotlib
      nixos:
      - python3Packages.matplotlib
      openembedded:
      - python3-matplotlib@meta-python
      opensuse:
      - python3-matplotlib
      osx:
        pip:
          depends:
          - pkg-config
          - freetype
          - libpng12-dev
          packages:
          - matplotlib
      rhel:
        '*':
        - python%{python3_pkgversion}-matplotlib
        '7': null
      slackware:
      - python3-matplotlib
      ubuntu:
      - python3-matplotlib
    python3-numba:
      debian:
      - python3-numba
      ubuntu:
      - python3-numba
    python3-numpy:
      alpine:
      - py3-numpy
      arch:
      - python-numpy
      debian:
      - python3-numpy
      fedora:
      - python3-numpy
      freebsd:
      - math/py-numpy
      gentoo:
      - dev-python/numpy
      nixos:
      - python3Packages.numpy
      openembedded:
      - python3-numpy@openembedded-core
      opensuse:
      - python3-numpy
      rhel:
      - python%{python3_pkgversion}-numpy
      ubuntu:
      - python3-numpy
    python3-pytest:
      alpine:
      - py3-pytest
      arch:
      - python-pytest
      debian:
      - python3-pytest
      fedora:
      - python3-pytest
      freebsd:
      - devel/py-pytest
      gentoo:
      - dev-python/pytest
      nixos:
      - python3Packages.pytest
      openembedded:
      - python3-pytest@openembedded-core
      opensuse:
      - python3-pytest
      osx:
        pip:
          packages:
          - pytest
      rhel:
      - python%{python3_pkgversion}-pytest
      ubuntu:
      - python3-pytest
    python3-rich:
      debian:
      - python3-rich
      fedora:
      - python3-rich
      gentoo:
      - rich
      nixos:
      - python3Packages.rich
      openembedded:
      - python3-rich@meta-python
      osx:
        pip:
          packages:
          - rich
      rhel:
        '*':
        - python3-rich
        '8': null
      ubuntu:
        '*':
        - python3-rich
        focal:
          pip:
            packages:
            - rich
    python3-rosbags-pip:
      debian:
        pip:
          packages:
          - rosbags
      osx:
        pip:
          packages:
          - rosbags
      ubuntu:
        pip:
          packages:
          - rosbags
    python3-scipy:
      arch:
      - python-scipy
      debian:
      - python3-scipy
      fedora:
      - python3-scipy
      freebsd:
      - py37-scipy
      gentoo:
      - sci-libs/scipy
      macports:
      - py37-scipy
      nixos:
      - python3Packages.scipy
      openembedded:
      - python3-scipy@meta-scipy
      opensuse:
      - python3-scipy
      osx:
        pip:
          depends:
          - gfortran
          packages:
          - scipy
      rhel:
      - python%{python3_pkgversion}-scipy
      ubuntu:
      - python3-scipy
    python3-setuptools:
      alpine:
      - py3-setuptools
      arch:
      - python-setuptools
      debian:
      - python3-setuptools
      fedora:
      - python3-setuptools
      freebsd:
      - devel/py-setuptools
      gentoo:
      - dev-python/setuptools
      nixos:
      - python3Packages.setuptools
      openembedded:
      - python3-setuptools@openembedded-core
      opensuse:
      - python3-setuptools
      osx:
        pip:
          packages:
          - setuptools
      rhel:
      - python%{python3_pkgversion}-setuptools
      ubuntu:
      - python3-setuptools
    python3-yaml:
      alpine:
      - py3-yaml
      arch:
      - python-yaml
      debian:
      - python3-yaml
      fedora:
      - python3-PyYAML
      freebsd:
      - devel/py-pyyaml
      gentoo:
      - dev-python/pyyaml
      nixos:
      - python3Packages.pyyaml
      openembedded:
      - python3-pyyaml@openembedded-core
      opensuse:
      - python3-PyYAML
      osx:
        pip:
          packages:
          - pyyaml
      rhel:
      - python%{python3_pkgversion}-yaml
      ubuntu:
      - python3-yaml
rosdistro_commit: 8468e88ccd523427f9131e39d2af0938f1c298b2

