"""Fixtures of the packaging tests: the package installed the two ways users get it.

* ``colcon_install`` and ``pip_prefix`` (session) build the package once per run, from a copy of the source
  tree, with ``colcon build`` and with a plain (non-editable) ``pip install --prefix``. Each is an
  :class:`Install`: ``install.executable("drive")`` resolves an executable the way ``ros2 run`` does and
  ``install.env`` is the environment ``ros2 run`` would give it. Start installed nodes like this::

      subprocess.Popen([str(colcon_install.executable("drive")), "--ros-args", ...], env=colcon_install.env)
"""

from __future__ import annotations

import os
import shutil
import subprocess
import sys
import sysconfig
from collections.abc import Callable, Mapping
from dataclasses import dataclass, field, replace
from pathlib import Path

import pytest

from dc_servo_friction.rosenv import ros_env

PACKAGE = "dc_servo_friction"
REPO = Path(__file__).resolve().parents[2]
#: What never belongs in a copy of the source tree (used when git cannot list the files).
NOT_SOURCE = (".git", ".venv", "build", "install", "log", "out", "*.egg-info", "__pycache__", ".*_cache")
#: Seconds a build step may take on a busy 2-core machine before the fixture gives up.
BUILD_TIMEOUT_S = 240.0



def ros2_run_resolve(package: str, executable: str, ament_prefix_path: str) -> Path:
    """Return the file ``ros2 run <package> <executable>`` would start, as ros2run does it.

    The package's prefix is the first entry of ``ament_prefix_path`` holding the ament index marker
    ``share/ament_index/resource_index/packages/<package>``; the executable must be an executable file
    ``<prefix>/lib/<package>/<executable>``.

    Raises:
        LookupError: no prefix has the package, or its prefix has no such executable file.
    """
    for prefix in filter(None, ament_prefix_path.split(os.pathsep)):
        if (Path(prefix) / "share/ament_index/resource_index/packages" / package).is_file():
            path = Path(prefix) / "lib" / package / executable
            if path.is_file() and os.access(path, os.X_OK):
                return path
            msg = f"package {package!r} (prefix {prefix}) has no executable {executable!r}: {path}"
            raise LookupError(msg)
    msg = f"package {package!r} not found in AMENT_PREFIX_PATH={ament_prefix_path!r}"
    raise LookupError(msg)


@dataclass(frozen=True)
class Install:
    """One installed copy of the package and the environment ``ros2 run`` would start its executables in."""

    kind: str
    """How it was installed: ``colcon`` or ``pip``."""
    prefix: Path
    """The prefix holding lib/, share/ and site-packages (for colcon: ``install/<package>``)."""
    site_packages: Path
    """The directory that holds the installed Python package."""
    env: dict[str, str] = field(repr=False)
    """os.environ plus this run's ROS variables, with the prefix first on AMENT_PREFIX_PATH and PYTHONPATH."""
    source: Path | None = None
    """For a symlink install: the source tree its Python code runs from."""

    def executable(self, name: str) -> Path:
        """Return ``<prefix>/lib/dc_servo_friction/<name>`` as ``ros2 run`` resolves it with :attr:`env`."""
        return ros2_run_resolve(PACKAGE, name, self.env["AMENT_PREFIX_PATH"])


def _copy_source(destination: Path) -> Path:
    """Copy the package's source files (tracked plus untracked, not ignored) to ``destination``."""
    listed = subprocess.run(
        ["git", "ls-files", "-z", "--cached", "--others", "--exclude-standard"],
        cwd=REPO,
        capture_output=True,
        check=False,
    )
    if listed.returncode == 0 and listed.stdout:
        for name in listed.stdout.decode().split("\0"):
            source = REPO / name
            if name and source.is_file():  # a tracked file deleted in the work tree is skipped
                (destination / name).parent.mkdir(parents=True, exist_ok=True)
                shutil.copy2(source, destination / name)
    else:  # not a git checkout (an unpacked archive): everything but build output and caches
        shutil.copytree(REPO, destination, ignore=shutil.ignore_patterns(*NOT_SOURCE), dirs_exist_ok=True)
    return destination


def _prepend(env: dict[str, str], name: str, *entries: str) -> None:
    """Put ``entries`` first on the path list ``env[name]``, dropping duplicates, like colcon's hooks."""
    rest = [item for item in env.get(name, "").split(os.pathsep) if item and item not in entries]
    env[name] = os.pathsep.join([*entries, *rest])


def apply_colcon_hooks(env: dict[str, str], prefix: Path, package: str = PACKAGE) -> None:
    """Apply the package's ``share/<pkg>/package.dsv`` to ``env`` as ``install/setup.bash`` would.

    Sourcing setup.bash in a test is fragile (it fails under ``set -u``); its work for a package is the
    list of ``.dsv`` hooks colcon wrote, which this reads the same way colcon's ``_local_setup_util`` does.
    """

    def process(dsv: Path) -> None:
        for line in dsv.read_text().splitlines():
            if not line.strip() or line.startswith("#"):
                continue
            kind, _, rest = line.partition(";")
            if kind == "source":
                hook = prefix / Path(rest).with_suffix(".dsv")
                if hook.is_file():  # the .sh/.bash twins of a .dsv do the same for shells
                    process(hook)
                continue
            name, *values = rest.split(";")
            paths = [str(prefix / value) if value else str(prefix) for value in values]
            if kind == "prepend-non-duplicate-if-exists":
                paths = [path for path in paths if Path(path).exists()]
            if kind in ("prepend-non-duplicate", "prepend-non-duplicate-if-exists"):
                _prepend(env, name, *paths)
            elif kind == "append-non-duplicate":
                kept = [item for item in env.get(name, "").split(os.pathsep) if item and item not in paths]
                env[name] = os.pathsep.join([*kept, *paths])
            elif kind == "set" or (kind == "set-if-unset" and not env.get(name)):
                env[name] = paths[0]

    process(prefix / "share" / package / "package.dsv")


def _run_build(cmd: list[str], cwd: Path, env: Mapping[str, str], what: str) -> None:
    """Run a build command; on failure, fail the requesting test with the command's output."""
    done = subprocess.run(cmd, cwd=cwd, env=env, capture_output=True, text=True, timeout=BUILD_TIMEOUT_S, check=False)
    if done.returncode != 0:
        pytest.fail(f"{what} exited {done.returncode}: {cmd}\n{done.stdout}\n{done.stderr}", pytrace=False)


def _build_env() -> dict[str, str]:
    """Return the environment for build commands: the run's ROS variables, no outer venv or PYTHONPATH."""
    env = ros_env(force_localhost=True)
    for key in ("VIRTUAL_ENV", "PYTHONPATH", "PIP_REQUIRE_VIRTUALENV"):
        env.pop(key, None)
    return env


def _underlay_env() -> dict[str, str]:
    """Return the environment a user has before sourcing an overlay: the venv (an ament prefix) as underlay."""
    env = ros_env(force_localhost=True)
    env.pop("PYTHONPATH", None)
    env["AMENT_PREFIX_PATH"] = env.get("AMENT_PREFIX_PATH") or sys.prefix
    return env


def colcon_build(workspace: Path, *extra_args: str) -> Path:
    """Run ``colcon build`` in ``workspace`` (``src/`` filled by the caller) and return its install base."""
    command = [sys.executable, "-m", "colcon", "--log-base", str(workspace / "log"), "build"]
    command += ["--base-paths", str(workspace / "src")]
    command += ["--build-base", str(workspace / "build"), "--install-base", str(workspace / "install")]
    command += list(extra_args)
    _run_build(command, workspace, _build_env(), "colcon build")
    return workspace / "install"


def colcon_install_of(install_base: Path, kind: str = "colcon") -> Install:
    """Return the :class:`Install` of the package in a colcon (isolated layout) install base."""
    from colcon_core.python_install_path import get_python_install_path

    prefix = install_base / PACKAGE
    env = _underlay_env()
    apply_colcon_hooks(env, prefix)
    site_packages = get_python_install_path("purelib", {"base": str(prefix), "platbase": str(prefix)})
    return Install(kind, prefix, site_packages, env)


@pytest.fixture(scope="session")
def ros2_run_lookup() -> Callable[[str, str, str], Path]:
    """:func:`ros2_run_resolve`, for tests that resolve against an AMENT_PREFIX_PATH of their own."""
    return ros2_run_resolve


@pytest.fixture(scope="session")
def colcon_install(tmp_path_factory: pytest.TempPathFactory) -> Install:
    """The package built once per run by ``colcon build`` (colcon-ros, ament_python) into a temp workspace."""
    workspace = tmp_path_factory.mktemp("colcon_ws")
    _copy_source(workspace / "src" / PACKAGE)
    return colcon_install_of(colcon_build(workspace))


@pytest.fixture(scope="session")
def colcon_symlink_install(tmp_path_factory: pytest.TempPathFactory) -> Install:
    """The package built once per run by ``colcon build --symlink-install``: Python code runs from ``src/``.

    Its :attr:`Install.source` is the copied source tree the install links to.
    """
    workspace = tmp_path_factory.mktemp("colcon_symlink_ws")
    source = _copy_source(workspace / "src" / PACKAGE)
    install = colcon_install_of(colcon_build(workspace, "--symlink-install"), kind="colcon-symlink")
    return replace(install, source=source)


@pytest.fixture(scope="session")
def pip_prefix(tmp_path_factory: pytest.TempPathFactory) -> Install:
    """The package installed once per run by a plain (wheel, non-editable) ``pip install --prefix``.

    ``--ignore-installed`` keeps pip from uninstalling this venv's editable install of the same package,
    which ``--prefix`` alone does.
    """
    source = _copy_source(tmp_path_factory.mktemp("pip_src"))
    prefix = tmp_path_factory.mktemp("pip_prefix")
    command = [sys.executable, "-m", "pip", "install", "--quiet", "--disable-pip-version-check"]
    command += ["--no-deps", "--no-build-isolation", "--ignore-installed", "--no-warn-script-location"]
    command += ["--prefix", str(prefix), "."]
    _run_build(command, source, _build_env(), "pip install --prefix")
    site_packages = Path(sysconfig.get_path("purelib", vars={"base": str(prefix), "platbase": str(prefix)}))
    env = _underlay_env()
    _prepend(env, "AMENT_PREFIX_PATH", str(prefix))
    _prepend(env, "PYTHONPATH", str(site_packages))
    _prepend(env, "PATH", str(prefix / "bin"))
    return Install("pip", prefix, site_packages, env)
