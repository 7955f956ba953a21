"""The pure packages (core, analysis, bag and sweep when present) never import rclpy, in any module.

Every module of each package is found by walking it (``pkgutil.walk_packages``), so a new module is
covered without a change here. Two checks: the modules import in a Python whose import of rclpy fails
(a blocking finder first on ``sys.meta_path``), and no module's source imports rclpy at all, not even
inside a function, where importing the module would not show it.
"""

from __future__ import annotations

import ast
import importlib.util
import subprocess
import sys
from pathlib import Path

import pytest

import dc_servo_friction

#: The packages that must run without ROS.
PURE = tuple(
    name
    for name in ("core", "analysis", "bag", "sweep")
    if importlib.util.find_spec(f"dc_servo_friction.{name}") is not None
)
#: Imports that would pull in ROS: rclpy itself and its C extension.
ROS = ("rclpy", "rpyutils")

IMPORT_ALL_WITHOUT_ROS = """
import importlib, importlib.abc, pkgutil, sys

class NoRos(importlib.abc.MetaPathFinder):
    def find_spec(self, name, path=None, target=None):
        if name.split(".")[0] in {ros}:
            raise ImportError(f"{{name}} is blocked: a pure package imported it")
        return None

sys.meta_path.insert(0, NoRos())
package = importlib.import_module({package!r})
names = [package.__name__]
names += [m.name for m in pkgutil.walk_packages(package.__path__, package.__name__ + ".")]
for name in names:
    importlib.import_module(name)
leaked = sorted(m for m in sys.modules if m.split(".")[0] in {ros})
assert not leaked, leaked
print(len(names))
"""


def _modules(package: str) -> list[Path]:
    root = Path(dc_servo_friction.__file__).parent / package
    return sorted(root.rglob("*.py"))


def test_every_pure_package_is_walked() -> None:
    assert PURE[:3] == ("core", "analysis", "bag")


@pytest.mark.parametrize("package", PURE)
def test_every_module_of_a_pure_package_imports_without_rclpy(package: str) -> None:
    code = IMPORT_ALL_WITHOUT_ROS.format(package=f"dc_servo_friction.{package}", ros=set(ROS))
    done = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=120, check=False)
    assert done.returncode == 0, done.stderr
    assert int(done.stdout) == len(_modules(package)), done.stdout  # every module file was imported


@pytest.mark.parametrize("package", PURE)
def test_no_module_of_a_pure_package_imports_rclpy_anywhere(package: str) -> None:
    found = []
    for path in _modules(package):
        for node in ast.walk(ast.parse(path.read_text(encoding="utf-8"))):
            names = [a.name for a in node.names] if isinstance(node, ast.Import) else []
            if isinstance(node, ast.ImportFrom) and node.module:
                names = [node.module]
            found += [f"{path.name}:{node.lineno} {n}" for n in names if n.split(".")[0] in ROS]
    assert not found, found
