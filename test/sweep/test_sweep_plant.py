"""``plant.friction.*`` sweep keys: only the real drive's friction changes, checked like ``friction.*``."""

from __future__ import annotations

from dataclasses import replace
from pathlib import Path

import pytest

from dc_servo_friction.analysis.metrics import compute
from dc_servo_friction.core.engine import simulate
from dc_servo_friction.core.params import Config
from dc_servo_friction.sweep.driver import run_sweep
from dc_servo_friction.sweep.spec import SweepError, build, expand
from dc_servo_friction.sweep.table import read

BASE = {"reference.duration": 0.5}


def _sweep(tmp_path: Path, name: str, grids: list[str]) -> dict[tuple[str, float], float]:
    spec = build(grids, [], n=None, seed=0, modes=["none", "lugre_feedforward"], base=BASE)
    run_sweep(spec, tmp_path / f"{name}.csv", workers=1, progress=False)
    frame = read(tmp_path / f"{name}.csv")
    key = grids[0].split("=")[0]
    return {(str(r["mode"]), float(r[key])): float(r["rms_error_rad"]) for _, r in frame.iterrows()}


def test_plant_friction_changes_only_the_real_drive(tmp_path: Path) -> None:
    plant = _sweep(tmp_path, "plant", ["plant.friction.Fc=0.02,0.03"])
    cfg = Config.from_values(BASE)
    for mode in ("none", "lugre_feedforward"):
        run_cfg = replace(cfg, compensation=replace(cfg.compensation, mode=mode))
        res = simulate(run_cfg, plant_friction=replace(cfg.friction, Fc=0.03))
        expected = compute(res.signals, cfg.analysis.stuck_velocity).rms_error_rad
        assert plant[(mode, 0.03)] == expected
    # the same value as a configuration key: lugre_feedforward then knows the plant's Fc
    known = _sweep(tmp_path, "known", ["friction.Fc=0.02,0.03"])
    assert known[("none", 0.03)] == plant[("none", 0.03)]
    assert known[("lugre_feedforward", 0.02)] == plant[("lugre_feedforward", 0.02)]
    assert known[("lugre_feedforward", 0.03)] < 0.9 * plant[("lugre_feedforward", 0.03)]


def test_plant_friction_keys_are_checked_like_friction_keys() -> None:
    with pytest.raises(SweepError, match=r"plant.friction.Fc=-1"):
        build(["plant.friction.Fc=-1"], [], n=None, seed=0, modes=["none"], base=BASE)
    with pytest.raises(SweepError, match=r"Fs >= friction.Fc"):
        expand(build(["plant.friction.Fc=0.05"], [], n=None, seed=0, modes=["none"], base=BASE))
    with pytest.raises(SweepError, match=r"plant.drive.R_A"):
        build(["plant.drive.R_A=1,2"], [], n=None, seed=0, modes=["none"], base=BASE)
