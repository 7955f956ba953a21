"""A live `ros2 param set` in lock-step: both nodes take it from one sample, and nothing before it changes.

Lock-step runs on simulation time (``use_sim_time``, the drive's ``/clock``), so a change's switch sample
(core.switch) lies on the clock the loop runs on. A new gain below the margin limit needs a whole-loop check:
in lock-step it runs in the set (nothing waits there), and the change applies a second of simulation time
after the set, past ``/clock``'s lag, on the controller and the model alike.
"""

from __future__ import annotations

import re
from pathlib import Path
from typing import Any

import numpy as np
import pytest

pytest.importorskip("rclpy")

from nodes_support import Cluster, no_traceback
from sensor_msgs.msg import JointState

from dc_servo_friction.contract import JOINT_TOPICS
from dc_servo_friction.core.engine import simulate
from dc_servo_friction.core.params import Config
from dc_servo_friction.core.schema import SPECS
from dc_servo_friction.rosenv import private_domain_id as fresh_domain
from dc_servo_friction.system import Probe, stamps_ns

DURATION_S = 5.0
PARAMS: dict[str, Any] = {
    "timing.mode": "lockstep",
    "timing.wait_subscribers": 1,
    "reference.duration": DURATION_S,
    "compensation.mode": "model_following",
    "timing.lockstep_peers": "controller model reference",  # no recorder: the probe records
}
SIM_TIME = {"use_sim_time": True}
KP_XD = 0.02  # a gain below the margin limit (the default is clamped): a new decision and a whole-loop check


def _by_stamp(msgs: list[JointState], n: int, dt_ns: int) -> np.ndarray:
    out = np.full(n, np.nan)
    for stamp, m in zip(stamps_ns(msgs), msgs, strict=True):
        k = round(stamp / dt_ns)
        if k < n:
            out[k] = m.position[0]
    return out


def test_a_live_gain_set_in_lockstep_applies_from_one_sample_and_leaves_the_samples_before_it(tmp_path: Path) -> None:
    from rclpy.parameter import Parameter
    from rclpy.parameter_client import AsyncParameterClient

    domain = fresh_domain()
    cluster = Cluster(domain, tmp_path)
    probe = Probe(domain, rt_priority=5)
    rec = {t: probe.record(t, JointState) for t in JOINT_TOPICS}  # every publisher waits for a subscriber
    config = Config.from_values(PARAMS)
    dt_ns = round(config.control.dt_s * 1e9)
    try:
        ref = cluster.start("reference", {**PARAMS, **SIM_TIME})
        model = cluster.start("model", {**PARAMS, **SIM_TIME})
        ctrl = cluster.start("controller", {**PARAMS, **SIM_TIME})
        drive = cluster.start("drive", {**PARAMS, "timing.drive_state_subscribers": 4})
        client = AsyncParameterClient(probe.node, "controller")
        probe.wait_for(client.services_are_ready, 60.0, "the controller's parameter services")
        probe.wait_for(lambda: len(rec["drive/state"]) > 2000, 60.0, "2000 lock-step samples")
        before = round(stamps_ns(rec["drive/state"][-1:])[0] / dt_ns)
        future = client.set_parameters([Parameter("control.Kp_xd", value=KP_XD)])
        probe.wait_for(future.done, 30.0, "the set's reply")
        assert future.result().results[0].successful, future.result().results[0].reason
        switched = re.compile(r"controller rebuilt from sample (\d+)")
        followed = re.compile(r"no-load loop with the new values from sample (\d+)")
        probe.wait_for(lambda: bool(switched.search(ctrl.stderr) and followed.search(model.stderr)), 30.0, "both")
        probe.wait_for(lambda: ref.proc.poll() is not None, 120.0, "the reference node to finish")
        assert ref.proc.returncode == 0, ref.stderr
        codes = cluster.stop_all()
    finally:
        cluster.stop_all()  # first: a probe destroyed while its peers leave can livelock
        probe.close()
    assert all(rc == 0 for rc in codes.values()), codes
    assert no_traceback(*(p.stderr for p in cluster.procs))
    assert drive.timing_report()["counters"]["deadline_misses"] == 0  # lock-step waits for every answer
    k_ctrl, k_model = int(switched.findall(ctrl.stderr)[-1]), int(followed.findall(model.stderr)[-1])
    rate = round(1.0 / config.control.dt_s)
    print(f"set at drive sample {before}: the controller switched at {k_ctrl}, the model at {k_model}")
    assert k_ctrl == k_model, (k_ctrl, k_model)
    # One second of simulation time after the set (core.switch.SWITCH_LEAD_S) on the nodes' clocks, which
    # follow /clock: up to timing.clock_divider samples behind the drive's newest sample, and the set
    # reaches the controller a few wall-clock milliseconds (hundreds of lock-step samples) after ``before``.
    lag = int(str(SPECS["timing.clock_divider"].default))
    assert before + rate - lag <= k_ctrl <= before + rate + 1000, (before, k_ctrl)
    # Up to the switch the run is the offline run of the start values, sample for sample; from there on the
    # new gain moves it away. Every sample of both topics is there once.
    n = round(DURATION_S * rate) + 1
    expected = simulate(config).signals
    theta, model_theta = (_by_stamp(rec[t], n, dt_ns) for t in ("drive/state", "model/state"))
    assert not np.isnan(theta).any() and not np.isnan(model_theta).any(), "a sample is missing"
    assert np.max(np.abs(theta[: k_ctrl + 1] - expected["theta"][: k_ctrl + 1])) <= 1e-9
    assert np.max(np.abs(model_theta[:k_model] - expected["model_theta"][:k_model])) <= 1e-12
    changed = np.max(np.abs(theta[k_ctrl + 1 :] - expected["theta"][k_ctrl + 1 :]))
    print(f"after the switch the position differs from the start values' run by up to {changed:.3g} rad")
    assert changed > 1e-6, "the new gain did not change the run"
    new = simulate(Config.from_values({**PARAMS, "control.Kp_xd": KP_XD})).signals
    assert np.max(np.abs(model_theta[k_model:] - new["model_theta"][k_model:])) <= 1e-12, "not the new no-load loop"
