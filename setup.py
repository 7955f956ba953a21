"""ament_python package dc_servo_friction (colcon build, pip install, ros2 run)."""

from glob import glob

from setuptools import find_packages, setup

PACKAGE = "dc_servo_friction"
NODES = ("drive", "model", "controller", "reference", "recorder")

setup(
    name=PACKAGE,
    version="0.1.0",
    packages=find_packages(include=[PACKAGE, f"{PACKAGE}.*"]),
    package_data={PACKAGE: ["py.typed"]},
    data_files=[
        ("share/ament_index/resource_index/packages", [f"resource/{PACKAGE}"]),
        (f"share/{PACKAGE}", ["package.xml"]),
        (f"share/{PACKAGE}/config", sorted(glob("config/*.yaml"))),
        # `pip install .` puts console scripts in bin/; `ros2 run` looks in lib/<pkg>.
        (f"lib/{PACKAGE}", [f"launchers/{name}" for name in (*NODES, "dc-servo")]),
    ],
    install_requires=["setuptools"],
    zip_safe=True,
    maintainer="dc_servo_friction developers",
    maintainer_email="dev@dc-servo-friction.invalid",
    description="DC servo drive with LuGre friction and non-model-based friction compensation (ROS 2 Jazzy).",
    license="Apache-2.0",
    python_requires=">=3.11",
    tests_require=["pytest"],
    entry_points={
        "console_scripts": [f"{name} = {PACKAGE}.nodes.{name}:main" for name in NODES]
        + [f"dc-servo = {PACKAGE}.cli.main:main"],
    },
)
