"""Reference trajectories: the paper's worst case (Figs. 2-3), sine, smoothed trapezoid, steps, scales."""

from __future__ import annotations

import math

import numpy as np
import pytest
from numpy.testing import assert_allclose

from dc_servo_friction.core.params import ReferenceParams
from dc_servo_friction.core.reference import (
    PAPER_AMPLITUDE_RAD,
    SCALES,
    duration_s,
    evaluate,
    frequency_hz,
    sample,
)

VS = 0.1  # [rad/s] the paper's Stribeck velocity


def test_paper_reference_peaks_at_a_tenth_of_the_stribeck_velocity() -> None:
    """A = 1e-2 rad, f = vs / (10 2π A): peak velocity A 2π f = vs / 10 = 0.01 rad/s (paper, Fig. 3)."""
    p = ReferenceParams(name="paper", amplitude=1.0e-2)
    f = frequency_hz(p, VS)
    assert_allclose(f, VS / (10.0 * 2.0 * math.pi * 1.0e-2), rtol=1e-15)
    traj = sample(p, VS, 1.0e-3)
    assert_allclose(np.max(np.abs(traj.velocity)), VS / 10.0, rtol=1e-12)
    assert_allclose(np.max(np.abs(traj.position)), 1.0e-2, rtol=1e-6)
    assert traj.position[0] == 0.0


def test_paper_reference_runs_two_periods() -> None:
    """Duration 2/f = 2 * 10 * 2π * 1e-2 / vs = 4π s = 12.566 s; 1 kHz samples t_k = k dt up to it."""
    p = ReferenceParams()
    dur = duration_s(p, VS)
    assert_allclose(dur, 4.0 * math.pi, rtol=1e-15)
    traj = sample(p, VS, 1.0e-3)
    assert len(traj) == math.floor(4.0 * math.pi / 1.0e-3) + 1 == 12567
    assert_allclose(np.diff(traj.t), 1.0e-3, rtol=1e-9)
    assert traj.t[-1] <= dur
    # Exactly two sign changes of the velocity per period: four reversals in the run.
    reversals = np.count_nonzero(np.diff(np.sign(traj.velocity)) != 0)
    assert reversals == 4


def test_paper_reference_velocity_is_the_derivative_of_its_position() -> None:
    p = ReferenceParams()
    t = np.linspace(0.0, 12.0, 200001)
    pos, vel = evaluate(p, VS, t)
    assert_allclose(np.gradient(pos, t)[1:-1], vel[1:-1], atol=1e-8 * np.max(np.abs(vel)))


@pytest.mark.parametrize("amplitude", SCALES)
def test_scales_share_the_paper_frequency(amplitude: float) -> None:
    """The scales set: same shape and frequency, amplitudes 1e-4 ... 1 rad, peak velocity 10 A vs / (10 * 1e-2)."""
    p = ReferenceParams(amplitude=amplitude)
    assert frequency_hz(p, VS) == frequency_hz(ReferenceParams(), VS)
    assert_allclose(
        np.max(np.abs(sample(p, VS, 1.0e-3).velocity)), VS / 10.0 * amplitude / PAPER_AMPLITUDE_RAD, rtol=1e-12
    )


def test_scales_cover_presliding_to_full_sliding() -> None:
    assert SCALES == (1.0e-4, 1.0e-3, 1.0e-2, 1.0e-1, 1.0)


def test_sine_reference_starts_at_rest() -> None:
    p = ReferenceParams(name="sine", amplitude=2.0e-3)
    traj = sample(p, VS, 1.0e-3)
    assert traj.position[0] == 0.0
    assert traj.velocity[0] == 0.0
    assert_allclose(np.max(traj.position), 4.0e-3, rtol=1e-6)
    assert np.min(traj.position) >= 0.0


def test_frequency_and_duration_overrides() -> None:
    p = ReferenceParams(frequency=2.0, periods=3.0)
    assert frequency_hz(p, VS) == 2.0
    assert duration_s(p, VS) == 1.5
    q = ReferenceParams(duration=0.2)
    assert duration_s(q, VS) == 0.2
    assert len(sample(q, VS, 1.0e-3)) == 201


TRAP = ReferenceParams(name="trapezoid", amplitude=1.0e-2, frequency=1.0)


def test_trapezoid_holds_at_plus_and_minus_a_and_zero() -> None:
    """Six equal segments per period: ramp 0->A, hold A, ramp A->-A, hold -A, ramp -A->0, hold 0."""
    a = TRAP.amplitude
    mid_holds = np.array([1.5, 3.5, 5.5]) / 6.0
    pos, vel = evaluate(TRAP, VS, mid_holds)
    assert_allclose(pos, [a, -a, 0.0], atol=1e-15)
    assert_allclose(vel, 0.0, atol=0.0)
    mid_ramps = np.array([0.5, 2.5, 4.5]) / 6.0
    pos, vel = evaluate(TRAP, VS, mid_ramps)
    assert_allclose(pos, [a / 2.0, 0.0, -a / 2.0], atol=1e-15)
    # Ramp s - sin(2πs)/2π has peak slope 2 at s = 1/2; the segment lasts T/6.
    assert_allclose(vel, [2.0 * a * 6.0, -4.0 * a * 6.0, 2.0 * a * 6.0], rtol=1e-12)


def test_trapezoid_is_continuous_in_position_and_velocity_with_rest_at_segment_ends() -> None:
    a = TRAP.amplitude
    eps = 1.0e-9
    for j in range(1, 13):  # every segment boundary of two periods
        tb = j / 6.0
        left, left_v = evaluate(TRAP, VS, np.array([tb - eps]))
        right, right_v = evaluate(TRAP, VS, np.array([tb + eps]))
        assert abs(left[0] - right[0]) < 1e-12 * a, j
        assert abs(left_v[0]) < 1e-6 * a and abs(right_v[0]) < 1e-6 * a, j
    # Everywhere: the velocity is the derivative of the position, and the acceleration stays bounded.
    t = np.linspace(0.0, 2.0, 400001)
    pos, vel = evaluate(TRAP, VS, t)
    assert_allclose(np.gradient(pos, t)[1:-1], vel[1:-1], atol=1e-6 * np.max(np.abs(vel)))
    acc = np.diff(vel) / np.diff(t)
    peak_acc = 4.0 * a * 2.0 * math.pi * 36.0  # ramp A -> -A: 2A (1 - cos 2πs) over T/6 = 1/6 s
    assert np.max(np.abs(acc)) <= peak_acc * (1.0 + 1e-6)


def test_steps_reference_steps_at_a_quarter_and_three_quarters_of_each_period() -> None:
    p = ReferenceParams(name="steps", amplitude=1.0e-3, frequency=1.0)
    t = np.array([0.0, 0.2499, 0.25, 0.5, 0.7499, 0.75, 1.0, 1.25, 1.7499])
    pos, vel = evaluate(p, VS, t)
    assert_allclose(pos, [0.0, 0.0, 1e-3, 1e-3, 1e-3, 0.0, 0.0, 1e-3, 1e-3], atol=0.0)
    assert np.all(vel == 0.0)


def test_unknown_reference_and_bad_period_are_refused() -> None:
    bad = object.__new__(ReferenceParams)  # bypass validation to reach the evaluator's own check
    for name, value in (
        ("name", "circle"),
        ("amplitude", 1.0),
        ("frequency", 1.0),
        ("periods", 1.0),
        ("duration", 0.0),
    ):
        object.__setattr__(bad, name, value)
    with pytest.raises(ValueError, match=r"reference.name = 'circle'"):
        evaluate(bad, VS, np.zeros(1))
    for dt in (0.0, -1.0e-3, math.nan):
        with pytest.raises(ValueError, match="dt_s"):
            sample(ReferenceParams(), VS, dt)
