"""Property tests (hypothesis) of the numerical core over random valid parameters and inputs.

Parameter ranges are physical ranges around the reference plant (a factor of about 4-10 each way),
Fs >= Fc always. Every property below is a statement that can be proved from eqs. 1-4 for the exact
discrete updates the core uses; the proofs are in the docstrings. Examples are few and derandomized (the same
on every run), with no deadline and no example database, so the module stays within ~20 s.
"""

from __future__ import annotations

import math
from dataclasses import replace

import numpy as np
from hypothesis import HealthCheck, assume, event, example, given, settings
from hypothesis import strategies as st

from dc_servo_friction.core.drive import DcDrive
from dc_servo_friction.core.engine import simulate
from dc_servo_friction.core.lugre import bristle_step, friction_force, stribeck
from dc_servo_friction.core.noload import NoLoadLoop
from dc_servo_friction.core.params import Config, ControlParams, DriveParams, FrictionParams
from dc_servo_friction.core.schedule import margins
from dc_servo_friction.core.schema import SCHEMA, SPECS, ConfigError, validate_value

# derandomize: the same examples on every run (reproducible CI on a noisy machine); database=None: nothing
# is written into the repository.
COMMON = {"deadline": None, "database": None, "derandomize": True, "suppress_health_check": [HealthCheck.too_slow]}
FAST = settings(max_examples=25, **COMMON)
SLOW = settings(max_examples=10, **COMMON)


def log_uniform(lo: float, hi: float) -> st.SearchStrategy[float]:
    return st.floats(math.log10(lo), math.log10(hi)).map(lambda e: 10.0**e)


@st.composite
def drives(draw: st.DrawFn) -> DriveParams:
    return DriveParams(
        R_A=draw(log_uniform(0.5, 8.0)),
        L_A=draw(log_uniform(1.0e-3, 2.0e-2)),
        K_phi=draw(log_uniform(0.03, 0.3)),
        J=draw(log_uniform(5.0e-5, 1.0e-3)),
        substeps=draw(st.integers(1, 20)),
    )


@st.composite
def frictions(draw: st.DrawFn, j: float = 2.0e-4) -> FrictionParams:
    sigma0 = draw(log_uniform(1.0e2, 1.0e4))
    fc = draw(log_uniform(5.0e-3, 0.1))
    return FrictionParams(
        sigma0=sigma0,
        sigma1=draw(st.floats(0.0, 2.0)) * math.sqrt(sigma0 * j),
        alpha2=draw(st.floats(0.0, 5.0e-3)),
        Fc=fc,
        Fs=fc * draw(st.floats(1.0, 3.0)),
        vs=draw(log_uniform(0.01, 1.0)),
    )


@st.composite
def controls(draw: st.DrawFn) -> ControlParams:
    return ControlParams(
        rate_hz=draw(log_uniform(500.0, 5000.0)),
        T_F=draw(log_uniform(2.0e-4, 5.0e-3)),
        wc_ratio=draw(st.floats(1.5, 6.0)),
    )


velocities = st.one_of(
    st.just(0.0), st.floats(-1.0e3, 1.0e3), log_uniform(1.0e-9, 1.0e-3), log_uniform(1.0e-9, 1.0e-3).map(lambda v: -v)
)


# --- the plant --------------------------------------------------------------------------------------------


@FAST
@given(
    d=drives(),
    data=st.data(),
    voltages=st.lists(
        st.one_of(st.floats(-60.0, 60.0), st.sampled_from([math.nan, math.inf, -math.inf])), min_size=20, max_size=150
    ),
)
def test_plant_stays_finite_and_within_its_limits(d: DriveParams, data: st.DataObject, voltages: list[float]) -> None:
    """The plant stays finite and inside its limits and its bristle bound.

    Any held voltages, NaN and inf included: the state stays finite, |i| <= current limit at every sample,
    the applied voltage within its limit, and the bristle within |z| <= Fs/sigma0 (eq. 1's invariant set).
    """
    f = data.draw(frictions(j=d.J))
    drive = DcDrive(d, f, 1.0e-3)
    bound = f.Fs / f.sigma0
    # One presliding step may overshoot by at most a_h |z| < 1e-9 of the bound (see the bristle test).
    tol = bound * (1.0e-12 + 1.0e-9 * drive.substeps * len(voltages))
    for u in voltages:
        drive.step(u)
        assert all(math.isfinite(x) for x in (drive.theta, drive.omega, drive.current, drive.z, drive.friction_torque))
        assert abs(drive.current) <= d.current_limit
        assert abs(drive.applied_voltage) <= d.voltage_limit
        assert abs(drive.z) <= bound + tol


@SLOW
@given(
    d=drives(),
    data=st.data(),
    mode=st.sampled_from(["none", "inverse_model", "model_following", "integral", "lugre_feedforward"]),
    name=st.sampled_from(["paper", "sine", "trapezoid", "steps"]),
    amplitude=log_uniform(1.0e-4, 1.0),
    frequency=log_uniform(0.05, 5.0),
)
def test_closed_loop_stays_finite_for_random_plants_and_references(  # noqa: PLR0917
    d: DriveParams, data: st.DataObject, mode: str, name: str, amplitude: float, frequency: float
) -> None:
    f = data.draw(frictions(j=d.J))
    cfg = Config(drive=d, friction=f)
    cfg = replace(
        cfg,
        compensation=replace(cfg.compensation, mode=mode),
        reference=replace(cfg.reference, name=name, amplitude=amplitude, frequency=frequency, duration=0.3),
    )
    s = simulate(cfg).signals
    for key in ("theta", "omega", "current", "voltage", "u_comp", "model_theta", "friction_torque"):
        assert np.all(np.isfinite(s[key])), key
    assert np.max(np.abs(s["voltage"])) <= d.voltage_limit
    assert np.max(np.abs(s["current"])) <= d.current_limit


# --- the bristle map (eq. 1) ----------------------------------------------------------------------------------

#: A plant's friction, a start deflection (fraction of Fs/sigma0) and up to 200 steps (velocity, step length).
BRISTLE_RUNS = {
    "f": frictions(),
    "z0_fraction": st.floats(-1.0, 1.0),
    "steps": st.lists(st.tuples(velocities, log_uniform(1.0e-7, 1.0e-1)), min_size=1, max_size=200),
}



@FAST
@given(**BRISTLE_RUNS)
def test_bristle_deflection_stays_within_fs_over_sigma0(
    f: FrictionParams, z0_fraction: float, steps: list[tuple[float, float]]
) -> None:
    """The bristle deflection never leaves |z| <= Fs/sigma0.

    |z| <= Fs/sigma0 is invariant: each exact step moves z toward z_ss = sgn(v) g(v)/sigma0, |z_ss| <= Fs/sigma0,
    by the fraction 1 - exp(-a h) in [0, 1], and z_mean by phi(a h) in [0, 1] (convex combinations); the
    tolerance only absorbs rounding.
    """
    bound = f.Fs / f.sigma0
    z = z0_fraction * bound
    for v, h in steps:
        z, z_mean, _ = bristle_step(z, v, h, f.sigma0, stribeck(v, f))
        tol = bound * (1.0e-12 + 1.0e-9 * len(steps))
        assert abs(z) <= bound + tol
        assert abs(z_mean) <= bound + tol


@FAST
@given(**BRISTLE_RUNS)
# Found by this property: a h = 1.8e-9, where the closed-form mean deflection lost 7 digits.
@example(
    f=FrictionParams(sigma0=100.0, sigma1=0.0, alpha2=0.0, Fc=10.0**-2.25, Fs=10.0**-2.25, vs=0.1),
    z0_fraction=0.0,
    steps=[(1.0e-6, 1.0e-7)],
)
def test_bristle_map_is_passive_with_storage_sigma0_z_squared_over_2(
    f: FrictionParams, z0_fraction: float, steps: list[tuple[float, float]]
) -> None:
    """The bristle map v -> sigma0 z is passive with storage sigma0 z^2 / 2.

    The map v -> sigma0 z is passive, unconditionally: with V = sigma0 z^2 / 2, eq. 1 gives
    dV/dt = sigma0 z v - sigma0^2 |v| z^2 / g(v) <= sigma0 z v, hence
    ∫_0^T sigma0 z v dt >= sigma0 z(T)^2/2 - sigma0 z(0)^2/2 (z(0) taken within |z| <= Fs/sigma0).
    With v held over each step the exact integral is sigma0 v h z_mean.
    """
    z0 = z0_fraction * f.Fs / f.sigma0
    z = z0
    work = 0.0
    scale = 0.0
    for v, h in steps:
        z, z_mean, _ = bristle_step(z, v, h, f.sigma0, stribeck(v, f))
        work += f.sigma0 * v * h * z_mean
        scale += abs(f.sigma0 * v * h * z_mean)
    stored = 0.5 * f.sigma0 * (z * z - z0 * z0)
    assert work >= stored - 1.0e-9 * (scale + 0.5 * f.sigma0 * (z * z + z0 * z0)) - 1e-300


@FAST
@given(
    f=frictions(),
    z0_fraction=st.floats(-1.0, 1.0),
    data=st.data(),
)
def test_lugre_friction_is_dissipative_where_sigma1_is_small_enough(
    f: FrictionParams, z0_fraction: float, data: st.DataObject
) -> None:
    """The full friction of eq. 2, F = sigma0 z + sigma1 dz/dt + alpha2 v, against V = sigma0 z^2/2.

    With ρ = sigma0 |v| / g(v) and dz/dt = v - ρ z, F v - dV/dt = sigma0 ρ z^2 - sigma1 ρ z v + (sigma1 + alpha2) v^2,
    a quadratic form in (z, v) that is >= 0 iff sigma1^2 ρ <= 4 sigma0 (sigma1 + alpha2), i.e.
    sigma1^2 |v| <= 4 g(v) (sigma1 + alpha2). Since g >= Fc, |v| <= 4 Fc (sigma1 + alpha2) / sigma1^2 suffices,
    and then ∫ F v dt >= sigma0 z(T)^2/2 - sigma0 z(0)^2/2 (dissipativity; cf. Barabanov & Ortega 2000, who show
    the LuGre map is not passive without a condition of this kind; see the counterexample below).
    """
    v_max = 1.0e3 if f.sigma1 < 1.0e-12 else min(1.0e3, 4.0 * f.Fc * (f.sigma1 + f.alpha2) / f.sigma1**2)
    steps = data.draw(
        st.lists(st.tuples(st.floats(-v_max, v_max), log_uniform(1.0e-7, 1.0e-1)), min_size=1, max_size=200)
    )
    z0 = z0_fraction * f.Fs / f.sigma0
    z = z0
    work = scale = 0.0
    for v, h in steps:
        z, z_mean, zdot_mean = bristle_step(z, v, h, f.sigma0, stribeck(v, f))
        p = v * h * friction_force(z_mean, zdot_mean, v, f)
        work += p
        scale += abs(p)
    stored = 0.5 * f.sigma0 * (z * z - z0 * z0)
    assert work >= stored - 1.0e-9 * (scale + 0.5 * f.sigma0 * (z * z + z0 * z0)) - 1e-300


def test_lugre_friction_is_not_dissipative_beyond_the_sigma1_condition() -> None:
    """Beyond the sigma1 condition the LuGre friction can return energy.

    Counterexample that shows the condition matters: at the defaults, start fully deflected
    (z0 = Fs/sigma0) and slide at v = 10 rad/s (sigma1^2 v = 2 > 4 g (sigma1 + alpha2) = 0.036). The bristle
    relaxes to Fc/sigma0 against the motion, sigma1 dz/dt v < 0, and the friction returns energy:
    ∫ F v dt < sigma0 (z(T)^2 - z0^2)/2.
    """
    f = FrictionParams()
    z0 = f.Fs / f.sigma0
    z, work, v, h = z0, 0.0, 10.0, 1.0e-7
    for _ in range(100):  # 10 µs = 5 relaxation times sigma0 v / Fc
        z, z_mean, zdot_mean = bristle_step(z, v, h, f.sigma0, stribeck(v, f))
        work += v * h * friction_force(z_mean, zdot_mean, v, f)
    stored = 0.5 * f.sigma0 * (z * z - z0 * z0)
    assert work < stored
    assert work < 0.0


# --- the no-load loop: reported stability against simulation ---------------------------------------------


@settings(max_examples=20, **COMMON)
@given(d=drives(), c=controls(), log_kp=st.floats(-1.0, 2.7))
def test_loop_reported_stable_is_stable_in_simulation_and_unstable_grows(
    d: DriveParams, c: ControlParams, log_kp: float
) -> None:
    """Reported stability agrees with simulating the no-load loop.

    margins(...).stable (closed-loop pole radius < 1) against the core's own no-load loop (drive + controller,
    limits lifted): a stable loop's step error decays to < 1 % of its peak within the time the pole radius
    predicts, an unstable loop's error grows past 100x the step.
    """
    kp = 10.0**log_kp
    m = margins(kp, d, c)
    r = m.max_pole_radius
    assume(abs(r - 1.0) > 2.0e-3)  # near-marginal loops would need very long runs to tell apart
    n = math.ceil(math.log(1.0e-4) / -abs(math.log(r))) + 300
    n = min(n, 20000)
    cfg = Config(drive=replace(d, voltage_limit=1.0e12, current_limit=1.0e12), control=c)
    loop = NoLoadLoop(cfg, kp)
    step = 1.0e-3
    err = np.abs(np.array([loop.step(step).state.theta for _ in range(n)]) - step)
    event("stable" if m.stable else "unstable")
    if m.stable:
        assert err[-50:].max() < 1.0e-2 * max(err.max(), step), (m, n)
    else:
        assert err[-50:].max() > 100.0 * step, (m, n)


@SLOW
@given(d=drives(), c=controls(), log_kp=st.floats(-1.0, 2.0))
def test_gain_margin_is_the_distance_to_instability(d: DriveParams, c: ControlParams, log_kp: float) -> None:
    """The reported gain margin is the gain increase the loop tolerates.

    A stable loop stays stable for every gain increase smaller than its gain margin and is unstable
    slightly beyond it (checked at 0.5, 0.9 and 0.98 of the margin in dB and at +0.05 dB).
    """
    kp = 10.0**log_kp
    m = margins(kp, d, c)
    assume(m.stable and math.isfinite(m.gain_margin_db) and m.gain_margin_db > 0.2)
    for fraction in (0.5, 0.9, 0.98):
        assert margins(kp * 10.0 ** (fraction * m.gain_margin_db / 20.0), d, c).stable, fraction
    assert not margins(kp * 10.0 ** ((m.gain_margin_db + 0.05) / 20.0), d, c).stable


# --- invalid parameters are always rejected -------------------------------------------------------------------

NUMERIC = [s for s in SCHEMA if s.kind in (int, float) and (s.low is not None or s.high is not None)]


@st.composite
def out_of_range(draw: st.DrawFn) -> tuple[str, float]:
    spec = draw(st.sampled_from(NUMERIC))
    choices = [st.sampled_from([math.nan, math.inf, -math.inf])]
    if spec.low is not None:
        below = st.floats(max_value=spec.low, exclude_max=not spec.low_open, allow_nan=False, allow_infinity=False)
        choices.append(below)
    if spec.high is not None:
        choices.append(st.floats(min_value=spec.high, exclude_min=True, allow_nan=False, allow_infinity=False))
    value = draw(st.one_of(choices))
    if spec.kind is int and math.isfinite(value):
        value = float(math.floor(value) if spec.low is not None and value < spec.low else math.ceil(value))
        assume((spec.low is not None and value < spec.low) or (spec.high is not None and value > spec.high))
    return spec.key, value


@settings(max_examples=200, **COMMON)
@given(case=out_of_range(), as_text=st.booleans())
def test_out_of_range_numbers_are_always_rejected_naming_the_key(case: tuple[str, float], as_text: bool) -> None:
    key, value = case
    raw: object = repr(value) if as_text else value
    try:
        validate_value(key, raw)
    except ConfigError as exc:
        msg = str(exc)
        assert key in msg
        assert SPECS[key].range_text() in msg
    else:
        raise AssertionError(f"{key} = {raw!r} was accepted")
    try:
        Config.from_values({key: raw})
    except ConfigError as exc:
        assert key in str(exc)
    else:
        if key.split(".")[0] in ("drive", "friction", "nominal", "control", "compensation", "reference", "analysis"):
            raise AssertionError(f"Config accepted {key} = {raw!r}")


any_value = st.one_of(
    st.none(),
    st.booleans(),
    st.integers(),
    st.integers(min_value=2**1023, max_value=2**1100),  # YAML ints beyond the float range
    st.floats(),
    st.text(max_size=12),
    st.lists(st.one_of(st.floats(), st.integers(), st.text(max_size=3)), max_size=4),
)


@settings(max_examples=300, **COMMON)
@given(key=st.sampled_from([s.key for s in SCHEMA]), value=any_value)
def test_validate_value_accepts_in_range_or_raises_config_error_never_anything_else(key: str, value: object) -> None:
    """validate_value either returns an in-range value or raises ConfigError.

    Any YAML-like value: either a value of the parameter's type within its range, or a ConfigError naming
    the key. Never another exception (that would escape the CLI as a traceback).
    """
    spec = SPECS[key]
    try:
        out = validate_value(key, value)
    except ConfigError as exc:
        assert key in str(exc)
        return
    assert isinstance(out, spec.kind)
    if spec.choices:
        assert out in spec.choices
    numbers = out if isinstance(out, list) else ([out] if spec.kind in (int, float) else [])
    for x in numbers:
        assert math.isfinite(x)
        if spec.low is not None:
            assert x > spec.low if spec.low_open else x >= spec.low
        if spec.high is not None:
            assert x <= spec.high


@settings(max_examples=100, **COMMON)
@given(fc=log_uniform(1.0e-6, 10.0), ratio=st.floats(1.0e-3, 1.0, exclude_max=True))
def test_static_friction_below_coulomb_is_always_rejected(fc: float, ratio: float) -> None:
    fs = fc * ratio
    assume(fs < fc)
    try:
        Config.from_values({"friction.Fc": fc, "friction.Fs": fs})
    except ConfigError as exc:
        assert "friction.Fs" in str(exc)
        assert "friction.Fc" in str(exc)
    else:
        raise AssertionError(f"Fs = {fs!r} < Fc = {fc!r} accepted")


@settings(max_examples=100, **COMMON)
@given(key=st.text(min_size=1, max_size=30))
def test_unknown_keys_are_always_rejected(key: str) -> None:
    assume(key not in SPECS)
    try:
        validate_value(key, 1.0)
    except ConfigError as exc:
        assert "unknown parameter" in str(exc)
        assert repr(key) in str(exc)
    else:
        raise AssertionError(f"unknown key {key!r} accepted")
