"""What we ship works the way ROS users run it: ``colcon build`` + ``ros2 run``, and a plain ``pip install``.

ros2cli, launch and rosbag2 are not installable from PyPI, so the tests prove it by structure: they build
the package (session fixtures ``colcon_install`` and ``pip_prefix`` in conftest.py), resolve every executable
the way ``ros2 run`` does (AMENT_PREFIX_PATH -> ament index marker -> ``<prefix>/lib/<pkg>/<exe>``), and start
the CLI from that exact path with the environment ``install/setup.bash`` would set.

Notes for whoever extends this: colcon-core needs setuptools < 80 (``colcon build --symlink-install`` runs
``setup.py develop``, which setuptools 80 removed); and ``colcon test`` exits 0 when tests fail unless given
``--return-code-on-test-failure``, which is one reason CI runs pytest itself and only builds with colcon.
"""

from __future__ import annotations

import ast
import configparser
import json
import os
import runpy
import shutil
import subprocess
import sys
import xml.etree.ElementTree as ET
from collections.abc import Callable
from pathlib import Path

import pytest

import dc_servo_friction
from dc_servo_friction.cli.main import SUBCOMMANDS
from dc_servo_friction.core import names
from dc_servo_friction.core.names import CLI_NAME, CONTAINER_NAME, NODE_NAMES
from dc_servo_friction.core.schema import SCHEMA
from dc_servo_friction.rosenv import ros_env

REPO = Path(__file__).resolve().parents[2]
PACKAGE = "dc_servo_friction"
#: The executables we ship: one per node, and the user-facing CLI.
EXECUTABLES = (*NODE_NAMES, CONTAINER_NAME, CLI_NAME)
#: exec_depends package.xml must declare: what the nodes import at run time.
EXEC_DEPENDS = {"rclpy", "std_msgs", "sensor_msgs", "diagnostic_msgs", "rosgraph_msgs"}
EXEC_DEPENDS |= {"python3-numpy", "python3-scipy", "launch", "launch_ros", "ament_index_python"}
#: Seconds an installed executable may take to answer --version/--help on a busy machine.
RUN_TIMEOUT_S = 60.0
INSTALLS = ("colcon_install", "pip_prefix")


def run(cmd: list[str], env: dict[str, str], cwd: Path) -> subprocess.CompletedProcess[str]:
    """Run ``cmd`` in ``cwd`` with ``env`` to completion and return what it did (no check; callers assert).

    ``cwd`` is never the repository: Python code must come from the install under test, not from ./.
    """
    return subprocess.run(cmd, env=env, cwd=cwd, capture_output=True, text=True, timeout=RUN_TIMEOUT_S, check=False)


def python(code: str) -> list[str]:
    """Return the command running ``code`` with this venv's interpreter, the one the console scripts name.

    ``-P`` keeps the working directory off sys.path, so an import resolves through PYTHONPATH and site-packages.
    """
    return [sys.executable, "-P", "-c", code]


def python_in(install, code: str) -> subprocess.CompletedProcess[str]:
    """Run ``code`` in the install's environment."""
    return run(python(code), env=install.env, cwd=install.prefix)


@pytest.fixture(params=INSTALLS)
def install(request: pytest.FixtureRequest):
    """Each of the two installs in turn."""
    return request.getfixturevalue(request.param)


# --- the source tree --------------------------------------------------------------------------------------


def test_package_xml_is_a_format3_ament_python_manifest_with_the_required_depends() -> None:
    from catkin_pkg.package import parse_package  # the parser colcon-ros and rosdep use

    parse_package(str(REPO / "package.xml")).validate()  # raises InvalidPackage with the reason
    root = ET.parse(REPO / "package.xml").getroot()
    assert root.get("format") == "3"
    assert root.findtext("name") == PACKAGE
    assert root.findtext("export/build_type") == "ament_python"
    declared = {element.text for element in root.iter("exec_depend")}
    assert not EXEC_DEPENDS - declared, f"package.xml lacks exec_depends {sorted(EXEC_DEPENDS - declared)}"
    assert root.findtext("version") == dc_servo_friction.__version__, "package.xml and __version__ disagree"


def test_setup_cfg_puts_scripts_where_ros2_run_looks() -> None:
    cfg = configparser.ConfigParser()
    cfg.read(REPO / "setup.cfg")
    assert cfg.get("develop", "script_dir") == f"$base/lib/{PACKAGE}"
    assert cfg.get("install", "install_scripts") == f"$base/lib/{PACKAGE}"
    assert (REPO / "resource" / PACKAGE).is_file(), "ament index marker resource/<pkg> is missing"


@pytest.mark.parametrize("name", EXECUTABLES)
def test_launcher_is_an_executable_shell_script_that_execs_its_own_console_script(name: str) -> None:
    launcher = REPO / "launchers" / name
    assert os.access(launcher, os.X_OK), f"{launcher} is not executable (git mode 100755)"
    text = launcher.read_text()
    assert text.startswith("#!/bin/sh\n")
    assert f'exec "$bin_dir/{name}" "$@"' in text
    assert subprocess.run(["sh", "-n", str(launcher)], check=False).returncode == 0


def test_setup_py_can_run_names_py_as_a_file_because_it_imports_nothing() -> None:
    tree = ast.parse(Path(names.__file__).read_text(encoding="utf-8"))
    imports = [ast.unparse(n) for n in ast.walk(tree) if isinstance(n, ast.Import | ast.ImportFrom)]
    assert imports == ["from __future__ import annotations"], imports
    ran = runpy.run_path(names.__file__)
    assert (ran["NODE_NAMES"], ran["CONTAINER_NAME"], ran["CLI_NAME"]) == (NODE_NAMES, CONTAINER_NAME, CLI_NAME)


def test_there_is_one_launcher_per_executable() -> None:
    assert sorted(path.name for path in (REPO / "launchers").iterdir()) == sorted(EXECUTABLES)


def test_launcher_without_its_console_script_fails_loudly(tmp_path: Path) -> None:
    lib = tmp_path / "lib" / PACKAGE
    lib.mkdir(parents=True)
    shutil.copy2(REPO / "launchers" / "drive", lib / "drive")
    done = run([str(lib / "drive")], env=ros_env(force_localhost=True), cwd=tmp_path)
    assert done.returncode == 127
    assert "no console script" in done.stderr


def test_child_processes_inherit_loopback_discovery_and_the_run_domain(ros_network, tmp_path: Path) -> None:
    code = "import os; print(os.environ['ROS_AUTOMATIC_DISCOVERY_RANGE'], os.environ['ROS_DOMAIN_ID'])"
    done = run(python(code), env=os.environ.copy(), cwd=tmp_path)
    assert done.returncode == 0, done.stderr
    assert done.stdout.split() == ["LOCALHOST", ros_network["ROS_DOMAIN_ID"]]
    assert 0 < int(ros_network["ROS_DOMAIN_ID"]) <= 232, "not the shared default 0, and a valid Fast DDS domain"


# --- the ros2 run lookup that the install tests rely on ---------------------------------------------------


def test_ros2_run_lookup_needs_the_marker_and_an_executable_file(
    tmp_path: Path, ros2_run_lookup: Callable[[str, str, str], Path]
) -> None:
    other, ours = tmp_path / "other", tmp_path / "ours"
    (other / "lib" / PACKAGE).mkdir(parents=True)  # executables without a marker are not a package
    (other / "lib" / PACKAGE / "drive").write_text("#!/bin/sh\n")
    (other / "lib" / PACKAGE / "drive").chmod(0o755)
    (ours / "share/ament_index/resource_index/packages").mkdir(parents=True)
    (ours / "share/ament_index/resource_index/packages" / PACKAGE).touch()
    (ours / "lib" / PACKAGE).mkdir(parents=True)
    (ours / "lib" / PACKAGE / "model").write_text("#!/bin/sh\n")  # not executable
    search = os.pathsep.join([str(other), str(ours)])
    with pytest.raises(LookupError, match="has no executable 'drive'"):
        ros2_run_lookup(PACKAGE, "drive", search)
    with pytest.raises(LookupError, match="has no executable 'model'"):
        ros2_run_lookup(PACKAGE, "model", search)
    with pytest.raises(LookupError, match="not found"):
        ros2_run_lookup(PACKAGE, "drive", str(other))
    (ours / "lib" / PACKAGE / "model").chmod(0o755)
    assert ros2_run_lookup(PACKAGE, "model", search) == ours / "lib" / PACKAGE / "model"


# --- both installs: colcon build and pip install --prefix -------------------------------------------------


@pytest.mark.parametrize("name", EXECUTABLES)
def test_ros2_run_finds_every_executable(install, name: str) -> None:
    path = install.executable(name)
    assert path == install.prefix / "lib" / PACKAGE / name
    interpreter = path.read_text().splitlines()[0].removeprefix("#!").split()[0]
    if install.kind == "colcon":  # colcon writes the console script itself, naming the build's interpreter
        assert Path(interpreter).samefile(sys.executable), path
    else:  # a wheel's launcher runs the console script pip wrote with the right interpreter into bin/
        assert interpreter == "/bin/sh", path
        assert os.access(install.prefix / "bin" / name, os.X_OK)


def test_ament_marker_manifest_and_config_are_installed(install) -> None:
    share = install.prefix / "share"
    assert (share / "ament_index/resource_index/packages" / PACKAGE).is_file()
    assert (share / PACKAGE / "package.xml").read_bytes() == (REPO / "package.xml").read_bytes()
    source_configs = sorted(path.name for path in (REPO / "config").glob("*.yaml"))
    assert source_configs, "config/ has no *.yaml parameter files (installed into share/<pkg>/config)"
    assert sorted(path.name for path in (share / PACKAGE / "config").glob("*.yaml")) == source_configs


def test_launch_file_is_installed_where_ros2_launch_finds_it(install) -> None:
    share = install.prefix / "share" / PACKAGE / "launch"
    source = sorted(path.name for path in (REPO / "launch").glob("*.launch.py"))
    assert "dc_servo.launch.py" in source
    assert sorted(path.name for path in share.glob("*.launch.py")) == source
    assert (share / "dc_servo.launch.py").read_bytes() == (REPO / "launch" / "dc_servo.launch.py").read_bytes()


def test_ament_index_python_finds_the_package_share_directory(install) -> None:
    env = dict(install.env, AMENT_PREFIX_PATH=str(install.prefix))  # this install only, not the venv
    code = f"from ament_index_python.packages import get_package_share_directory as share; print(share({PACKAGE!r}))"
    done = run(python(code), env=env, cwd=install.prefix)
    assert done.returncode == 0, done.stderr
    assert Path(done.stdout.strip()) == install.prefix / "share" / PACKAGE


def test_every_console_script_loads_from_the_installed_copy(install) -> None:
    code = f"""
import importlib.metadata, json, sys
(dist,) = importlib.metadata.distributions(path=[{str(install.site_packages)!r}])
scripts = {{}}
for entry in dist.entry_points.select(group="console_scripts"):
    entry.load()
    scripts[entry.name] = sys.modules[entry.module].__file__
print(json.dumps(scripts))
"""
    done = python_in(install, code)
    assert done.returncode == 0, done.stderr
    scripts = json.loads(done.stdout.splitlines()[-1])
    assert sorted(scripts) == sorted(EXECUTABLES)
    for name, module_file in scripts.items():
        assert Path(module_file).is_relative_to(install.site_packages), f"{name} ran {module_file}, not the install"


def test_installed_cli_runs_like_ros2_run_starts_it(install) -> None:
    dc_servo = str(install.executable(CLI_NAME))
    version = run([dc_servo, "--version"], env=install.env, cwd=install.prefix)
    assert version.returncode == 0, version.stderr
    assert version.stdout.strip() == f"dc-servo {dc_servo_friction.__version__}"
    params = run([dc_servo, "params"], env=install.env, cwd=install.prefix)
    assert params.returncode == 0, params.stderr
    assert SCHEMA[0].key in params.stdout
    usage = run([dc_servo, "--help"], env=install.env, cwd=install.prefix)
    assert usage.returncode == 0, usage.stderr
    assert all(name in usage.stdout for name, _ in SUBCOMMANDS)


def test_pip_install_puts_console_scripts_on_path_and_keeps_the_editable_install(pip_prefix, tmp_path: Path) -> None:
    for name in EXECUTABLES:
        assert shutil.which(name, path=pip_prefix.env["PATH"]) == str(pip_prefix.prefix / "bin" / name)
    # `pip install --prefix` uninstalls the environment's copy of the package unless told --ignore-installed.
    where = "import dc_servo_friction; print(dc_servo_friction.__file__)"
    done = run(python(where), env=os.environ.copy(), cwd=tmp_path)
    assert done.returncode == 0, done.stderr
    assert Path(done.stdout.strip()) == Path(dc_servo_friction.__file__)


# --- colcon build --symlink-install (what most ROS developers type) ---------------------------------------


def test_colcon_symlink_install_runs_the_source_in_place(colcon_symlink_install) -> None:
    install = colcon_symlink_install
    for name in EXECUTABLES:
        install.executable(name)
    done = run([str(install.executable(CLI_NAME)), "--version"], env=install.env, cwd=install.prefix)
    assert done.returncode == 0, done.stderr
    located = python_in(install, "import dc_servo_friction; print(dc_servo_friction.__file__)")
    assert located.returncode == 0, located.stderr
    assert Path(located.stdout.strip()).resolve().is_relative_to(install.source.resolve())
