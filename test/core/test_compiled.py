"""The compiled engine runs the same kernels as the classes: same samples, kernels shared, no numba on the node path.

The reference for every comparison is the ``python`` backend, which steps DcDrive, NoLoadLoop and
PositionController (the classes the nodes run) through the same kernel functions the compiled loop calls.
"""

from __future__ import annotations

import inspect
import json
import math
import os
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from dc_servo_friction.core import compiled, controller, drive, filters, jit, kernel, lugre
from dc_servo_friction.core.engine import simulate, with_overrides
from dc_servo_friction.core.names import COMPENSATION_MODES, ENGINE_BACKENDS, REFERENCE_NAMES
from dc_servo_friction.core.params import Config

CASES = [(ref, mode, "measured") for ref in REFERENCE_NAMES for mode in COMPENSATION_MODES] + [
    (ref, "inverse_model", "command") for ref in REFERENCE_NAMES
]


@pytest.mark.parametrize(("reference", "mode", "u_hat_source"), CASES)
def test_compiled_loop_reproduces_the_class_path(reference: str, mode: str, u_hat_source: str) -> None:
    cfg = with_overrides(
        Config(), compensation={"mode": mode, "u_hat_source": u_hat_source}, reference={"name": reference}
    )
    fast = simulate(cfg, backend="compiled")
    slow = simulate(cfg, backend="python")
    assert fast.meta["backend"] == "compiled"
    assert slow.meta["backend"] == "python"
    assert set(fast.signals) == set(slow.signals)
    assert float(np.max(np.abs(fast.signals["theta"] - slow.signals["theta"]))) <= 1.0e-12
    for name, values in slow.signals.items():
        np.testing.assert_allclose(fast.signals[name], values, rtol=0.0, atol=1.0e-12, err_msg=name)
    assert np.ptp(slow.signals["theta"]) > 0.0  # the loop moved: the comparison is not between two zeros


def test_compiled_loop_with_a_different_plant_friction_and_trajectory() -> None:
    from dataclasses import replace

    from dc_servo_friction.core.reference import Trajectory

    cfg = with_overrides(Config(), compensation={"mode": "lugre_feedforward"})
    plant = replace(cfg.friction, Fs=cfg.friction.Fs * 1.5)
    t = np.arange(2000) * cfg.control.dt_s
    traj = Trajectory(t, 1e-3 * np.sin(2.0 * math.pi * t), np.zeros_like(t))
    fast = simulate(cfg, trajectory=traj, plant_friction=plant, backend="compiled")
    slow = simulate(cfg, trajectory=traj, plant_friction=plant, backend="python")
    for name, values in slow.signals.items():
        np.testing.assert_allclose(fast.signals[name], values, rtol=0.0, atol=1.0e-12, err_msg=name)


def test_compiled_progress_reports_increasing_fractions_up_to_one() -> None:
    calls: list[float] = []
    simulate(Config(), progress=calls.append, backend="compiled")
    assert len(calls) >= 5
    assert calls == sorted(calls)
    assert calls[-1] == 1.0


def test_compiled_run_reports_its_start_up() -> None:
    res = simulate(Config(), backend="compiled")
    assert isinstance(res.meta["jit_startup_s"], float)
    assert res.meta["jit_startup_s"] > 0.0
    assert isinstance(res.meta["jit_cache_hit"], bool)


def test_unknown_backend_is_refused() -> None:
    assert ENGINE_BACKENDS == ("compiled", "python")
    with pytest.raises(ValueError, match=r"backend = 'fast' is not allowed: expected one of compiled, python"):
        simulate(Config(), backend="fast")


def test_every_per_sample_equation_is_a_kernel() -> None:
    names = {f"{fn.__module__.rsplit('.', 1)[-1]}.{fn.__name__}" for fn in kernel.kernels()}
    assert {
        "lugre.stribeck_g",
        "lugre.bristle_step",
        "lugre.lugre_force",
        "lugre.observer_update",
        "drive.drive_step",
        "filters.tf_update",
        "filters.qfilter_update",
        "controller.eq9_voltage",
        "controller.controller_step",
    } <= names
    # the classes call the kernels themselves, not a copy
    assert "drive_step(" in inspect.getsource(drive.DcDrive.step)
    assert "controller_step(" in inspect.getsource(controller.PositionController.step)
    assert "qfilter_update(" in inspect.getsource(filters.QFilter.update)
    assert "tf_update(" in inspect.getsource(filters.DiscreteTF.update)
    assert "observer_update(" in inspect.getsource(lugre.LuGreObserver.update)
    assert "controller_step(" in inspect.getsource(compiled.closed_loop)
    assert "drive_step(" in inspect.getsource(compiled.closed_loop)


def test_cache_stamp_covers_every_kernel_module() -> None:
    files = sorted({inspect.getfile(fn) for fn in kernel.kernels()})
    assert {f.rsplit("/", 1)[-1] for f in files} >= {"lugre.py", "drive.py", "filters.py", "controller.py"}
    stamp = jit._sources_stamp(tuple(files))
    assert stamp != jit._sources_stamp(tuple(files[:-1]))


def test_nodes_and_classes_do_not_import_numba() -> None:
    code = (
        "import sys\n"
        "import dc_servo_friction.nodes.drive, dc_servo_friction.nodes.controller, dc_servo_friction.nodes.model\n"
        "from dc_servo_friction.core.engine import simulate\n"
        "from dc_servo_friction.core.params import Config\n"
        "simulate(Config(), backend='python')\n"
        "assert 'numba' not in sys.modules, 'numba imported'\n"
    )
    subprocess.run([sys.executable, "-c", code], check=True, timeout=300)


def test_numba_cache_dir_is_honoured_and_a_second_process_loads_the_cache(tmp_path: Path) -> None:
    code = (
        "import json\n"
        "from dc_servo_friction.core.engine import simulate\n"
        "from dc_servo_friction.core.params import Config\n"
        "print(json.dumps(simulate(Config()).meta))\n"
    )
    env = {**os.environ, "NUMBA_CACHE_DIR": str(tmp_path)}
    runs = [
        json.loads(subprocess.run([sys.executable, "-c", code], env=env, capture_output=True, text=True, check=True,
                                  timeout=600).stdout.strip().splitlines()[-1])
        for _ in range(2)
    ]  # fmt: skip
    assert [r["jit_cache_hit"] for r in runs] == [False, True]
    assert any(tmp_path.rglob("*.nbi"))
