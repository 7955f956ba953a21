"""ament_python package dc_servo_friction: one setup.py for `colcon build`, `pip install` and `ros2 run`.

Where the executables land, by install path:

* ``colcon build`` (with or without ``--symlink-install``) and ``setup.py install|develop`` read the script
  dirs of setup.cfg and write the console scripts straight into ``<prefix>/lib/dc_servo_friction``, where
  ``ros2 run`` looks for them.
* A wheel (``pip install .``, ``pip install --prefix``) always puts console scripts into ``<prefix>/bin``.
  So wheels, and only wheels, also carry ``launchers/<exe>`` as data files in ``lib/dc_servo_friction``;
  each launcher execs ``<prefix>/bin/<exe>``. Adding them for colcon too would put two files on one path
  and the winner would depend on setuptools' command order.

Name, version, description, maintainer and license come from package.xml, the one manifest ROS tools read.
The executables' names come from ``dc_servo_friction/core/names.py``, run as a file: it imports nothing, so
neither the package nor its dependencies are imported at build time.
"""

from __future__ import annotations

import runpy
import xml.etree.ElementTree as ET
from glob import glob
from pathlib import Path

from setuptools import find_packages, setup

try:
    from setuptools.command.bdist_wheel import bdist_wheel
except ImportError:  # setuptools < 70.1 keeps bdist_wheel in the wheel package
    from wheel.bdist_wheel import bdist_wheel

HERE = Path(__file__).resolve().parent
MANIFEST = ET.parse(HERE / "package.xml").getroot()
PACKAGE = MANIFEST.findtext("name", "").strip()
NAMES = runpy.run_path(str(HERE / PACKAGE / "core" / "names.py"))
#: One executable per node; ``ros2 run dc_servo_friction <name>`` starts ``dc_servo_friction.nodes.<name>:main``.
NODES: tuple[str, ...] = NAMES["NODE_NAMES"]
#: The container of several nodes in one process (``dc_servo_friction.nodes.servo:main``).
CONTAINER: str = NAMES["CONTAINER_NAME"]
#: The user-facing CLI.
CLI: str = NAMES["CLI_NAME"]
EXECUTABLES = (*NODES, CONTAINER, CLI)
LIB_DIR = f"lib/{PACKAGE}"


class BdistWheelWithLaunchers(bdist_wheel):
    """A wheel that also installs ``lib/<pkg>/<exe>`` launchers, so ``ros2 run`` finds a pip install."""

    def finalize_options(self) -> None:
        """Add the launchers to the data files of this build only."""
        super().finalize_options()
        launchers = [f"launchers/{name}" for name in EXECUTABLES]
        self.distribution.data_files = [*(self.distribution.data_files or []), (LIB_DIR, launchers)]


setup(
    name=PACKAGE,
    version=MANIFEST.findtext("version", "").strip(),
    packages=find_packages(include=[PACKAGE, f"{PACKAGE}.*"]),
    package_data={PACKAGE: ["py.typed", "fastdds_loopback.xml"]},
    data_files=[
        ("share/ament_index/resource_index/packages", [f"resource/{PACKAGE}"]),
        (f"share/{PACKAGE}", ["package.xml"]),
        (f"share/{PACKAGE}/config", sorted(glob("config/*.yaml"))),
        (f"share/{PACKAGE}/launch", sorted(glob("launch/*.launch.py"))),
    ],
    # Runtime dependencies are declared in package.xml (rosdep, colcon) and pinned in requirements.txt (pip);
    # none here, so that a pip install never pulls unpinned versions beside the pinned ones.
    install_requires=[],
    # `dc-servo sweep --scheduler`: the Dask versions requirements-dev.txt pins and the tests run.
    extras_require={"cluster": ["dask==2026.8.0", "distributed==2026.8.0"]},
    zip_safe=True,
    maintainer=MANIFEST.findtext("maintainer", "").strip(),
    maintainer_email=MANIFEST.find("maintainer").get("email", ""),
    description=" ".join(MANIFEST.findtext("description", "").split()),
    license=MANIFEST.findtext("license", "").strip(),
    python_requires=">=3.11",
    entry_points={
        "console_scripts": [f"{name} = {PACKAGE}.nodes.{name}:main" for name in (*NODES, CONTAINER)]
        + [f"{CLI} = {PACKAGE}.cli.main:main"],
    },
    cmdclass={"bdist_wheel": BdistWheelWithLaunchers},
)
