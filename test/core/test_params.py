"""Parameter schema and validated parameter sets: defaults, ranges, cross-field rules, error messages.

Every rejection must be a ConfigError (a ValueError) whose one-line message names the key, the offending
value and the allowed range, so a user can fix the input without reading code.
"""

from __future__ import annotations

import dataclasses
import math
import random
from pathlib import Path

import pytest
from numpy.testing import assert_allclose

from dc_servo_friction.core.params import (
    CompensationParams,
    Config,
    ControlParams,
    DriveParams,
    FrictionParams,
    ReferenceParams,
)
from dc_servo_friction.core.schema import (
    SCHEMA,
    SPECS,
    ConfigError,
    Value,
    defaults,
    load_config_file,
    parse_set,
    resolve,
    spec_for,
    validate_value,
)


def test_config_error_is_a_value_error() -> None:
    assert issubclass(ConfigError, ValueError)


def test_defaults_are_the_reference_plant() -> None:
    """Drive and friction defaults are the reference plant (fixed values); sigma1 = sqrt(sigma0 J)."""
    cfg = Config()
    d, f = cfg.drive, cfg.friction
    assert (d.R_A, d.L_A, d.K_phi, d.J, d.voltage_limit, d.current_limit) == (2.0, 4.0e-3, 0.1, 2.0e-4, 24.0, 5.0)
    assert (f.sigma0, f.alpha2, f.Fc, f.Fs, f.vs) == (1.0e3, 5.0e-4, 0.02, 0.03, 0.1)
    assert_allclose(f.sigma1, math.sqrt(f.sigma0 * d.J), rtol=1e-15)
    assert f.enabled
    assert cfg.reference.name == "paper"


def test_every_schema_default_validates_and_builds_a_config() -> None:
    for spec in SCHEMA:
        assert validate_value(spec.key, spec.default) == spec.default, spec.key
        assert spec.description, spec.key
    cfg = Config.from_values(defaults())
    assert cfg == Config()


def test_config_round_trips_through_dotted_values() -> None:
    cfg = Config.from_values({"drive.R_A": 2.5, "friction.enabled": False, "control.Kp_table_xd": [1e-3, 1.0]})
    assert Config.from_values(cfg.to_values()) == cfg
    assert cfg.to_values()["drive.R_A"] == 2.5
    assert cfg.control.Kp_table_xd == (1e-3, 1.0)


def test_nominal_factors_scale_the_controllers_view_of_the_drive() -> None:
    cfg = Config.from_values({"nominal.R_A_factor": 1.2, "nominal.J_factor": 0.5, "nominal.L_A_factor": 2.0})
    n = cfg.nominal_drive
    assert_allclose([n.R_A, n.L_A, n.K_phi, n.J], [2.4, 8.0e-3, 0.1, 1.0e-4], rtol=1e-15)
    assert cfg.drive.R_A == 2.0


def assert_names(exc: pytest.ExceptionInfo[ConfigError], *parts: str) -> None:
    msg = str(exc.value)
    assert "\n" not in msg, msg
    for part in parts:
        assert part in msg, f"{part!r} not in {msg!r}"


# (key, bad value, text naming the value, text naming the range)
OUT_OF_RANGE = [
    ("drive.R_A", 0.0, "0.0", "(0, inf) ohm"),
    ("drive.R_A", -1.0, "-1.0", "(0, inf) ohm"),
    ("drive.L_A", 0.0, "0.0", "(0, inf) H"),
    ("drive.K_phi", -0.1, "-0.1", "(0, inf) N*m/A"),
    ("drive.J", 0.0, "0.0", "(0, inf) kg*m^2"),
    ("drive.voltage_limit", -24.0, "-24.0", "(0, inf) V"),
    ("drive.current_limit", 0.0, "0.0", "(0, inf) A"),
    ("drive.substeps", 0, "0", "[1, 1000]"),
    ("drive.substeps", 5000, "5000", "[1, 1000]"),
    ("friction.sigma0", 0.0, "0.0", "(0, inf) N*m/rad"),
    ("friction.sigma1", -1.0e-3, "-0.001", "[0, inf) N*m*s/rad"),
    ("friction.alpha2", -1.0, "-1.0", "[0, inf) N*m*s/rad"),
    ("friction.Fc", 0.0, "0.0", "(0, inf) N*m"),
    ("friction.vs", 0.0, "0.0", "(0, inf) rad/s"),
    ("friction.vs", -0.1, "-0.1", "(0, inf) rad/s"),
    ("control.rate_hz", 0.0, "0.0", "[1, 100000] Hz"),
    ("control.rate_hz", -1000.0, "-1000.0", "[1, 100000] Hz"),
    ("control.rate_hz", 2.0e5, "200000.0", "[1, 100000] Hz"),
    ("control.T_F", 0.0, "0.0", "(0, inf) s"),
    ("control.wc_ratio", 0.5, "0.5", "[1, 100]"),
    ("compensation.gain", 3.0, "3.0", "[0, 2]"),
    ("compensation.tau_q", -1.0e-3, "-0.001", "(0, inf) s"),
    ("reference.amplitude", 0.0, "0.0", "(0, inf) rad"),
    ("reference.duration", -1.0, "-1.0", "[0, inf) s"),
]


@pytest.mark.parametrize(("key", "value", "value_text", "range_text"), OUT_OF_RANGE)
def test_out_of_range_value_is_refused_naming_key_value_and_range(
    key: str, value: float, value_text: str, range_text: str
) -> None:
    with pytest.raises(ConfigError) as info:
        validate_value(key, value)
    assert_names(info, key, value_text, range_text, "out of range")
    with pytest.raises(ConfigError) as info2:
        Config.from_values({key: value})
    assert_names(info2, key, value_text)


@pytest.mark.parametrize("value", [math.nan, math.inf, -math.inf, "nan", "inf"])
@pytest.mark.parametrize(
    "key", ["drive.R_A", "drive.J", "friction.Fs", "friction.sigma1", "control.rate_hz", "reference.frequency"]
)
def test_non_finite_value_is_refused(key: str, value: object) -> None:
    with pytest.raises(ConfigError) as info:
        validate_value(key, value)
    assert_names(info, key, "finite numbers")
    assert ("nan" in str(info.value)) or ("inf" in str(info.value))


@pytest.mark.parametrize(
    ("make", "parts"),
    [
        (lambda: DriveParams(R_A=0.0), ("drive.R_A", "0.0", "(0, inf) ohm")),
        (lambda: DriveParams(J=-2e-4), ("drive.J", "-0.0002", "(0, inf)")),
        (lambda: FrictionParams(vs=0.0), ("friction.vs", "0.0", "(0, inf) rad/s")),
        (lambda: FrictionParams(Fs=math.nan), ("friction.Fs", "nan")),
        (lambda: ControlParams(rate_hz=-1.0), ("control.rate_hz", "-1.0", "[1, 100000] Hz")),
        (lambda: CompensationParams(mode="magic"), ("compensation.mode", "'magic'", "one of none, inverse_model")),
        (lambda: ReferenceParams(name="circle"), ("reference.name", "'circle'", "one of paper, sine")),
    ],
)
def test_dataclass_constructors_validate_like_the_schema(make: object, parts: tuple[str, ...]) -> None:
    with pytest.raises(ValueError) as info:
        make()  # type: ignore[operator]
    assert isinstance(info.value, ConfigError)
    assert_names(info, *parts)


@pytest.mark.parametrize(("fc", "fs"), [(0.02, 0.01), (0.03, 0.0299999)])
def test_static_friction_below_coulomb_is_refused(fc: float, fs: float) -> None:
    with pytest.raises(ConfigError) as info:
        FrictionParams(Fc=fc, Fs=fs)
    assert_names(info, "friction.Fs", repr(fs), "friction.Fc", repr(fc), ">=")
    with pytest.raises(ConfigError):
        Config.from_values({"friction.Fc": fc, "friction.Fs": fs})


def test_static_friction_equal_to_coulomb_is_allowed() -> None:
    assert FrictionParams(Fc=0.02, Fs=0.02).Fs == 0.02


def test_boundaries_of_closed_ranges_are_allowed() -> None:
    assert validate_value("friction.sigma1", 0.0) == 0.0
    assert validate_value("control.rate_hz", 1.0) == 1.0
    assert validate_value("control.rate_hz", 1.0e5) == 1.0e5
    assert validate_value("control.wc_ratio", 1.0) == 1.0
    assert validate_value("drive.substeps", 1000) == 1000


@pytest.mark.parametrize(
    ("key", "suggestion"),
    [
        ("drive.RA", "drive.R_A"),
        ("drive.r_a", "drive.R_A"),
        ("friction.sigma_0", "friction.sigma0"),
        ("control.rate", "control.rate_hz"),
    ],
)
def test_unknown_key_is_refused_with_the_nearest_valid_name(key: str, suggestion: str) -> None:
    with pytest.raises(ConfigError) as info:
        validate_value(key, 1.0)
    assert_names(info, "unknown parameter", repr(key), f"did you mean {suggestion}?")
    with pytest.raises(ConfigError) as info2:
        Config.from_values({key: 1.0})
    assert_names(info2, repr(key), suggestion)
    with pytest.raises(ConfigError):
        spec_for(key)


def test_unknown_choice_is_refused_with_a_suggestion() -> None:
    with pytest.raises(ConfigError) as info:
        validate_value("compensation.mode", "inverse_modle")
    assert_names(
        info, "compensation.mode", "'inverse_modle'", "one of none, inverse_model", "did you mean inverse_model?"
    )


@pytest.mark.parametrize(
    ("key", "value"),
    [
        ("drive.R_A", "abc"),
        ("drive.R_A", True),
        ("drive.R_A", [1.0]),
        ("drive.R_A", None),
        ("drive.substeps", 2.5),
        ("drive.substeps", "ten"),
        ("friction.enabled", "maybe"),
        ("friction.enabled", 2),
        ("compensation.mode", 3),
        ("control.Kp_table_xd", "1, x"),
        ("control.Kp_table_xd", []),
        ("control.Kp_table_xd", [1.0, "a"]),
        ("control.Kp_table_xd", 1.0),
    ],
)
def test_wrong_type_is_refused_naming_key_and_value(key: str, value: object) -> None:
    with pytest.raises(ConfigError) as info:
        validate_value(key, value)
    assert_names(info, key, repr(value), "expected")


def test_strings_are_parsed_like_cli_text() -> None:
    assert validate_value("drive.R_A", "2.5") == 2.5
    assert validate_value("drive.R_A", "1e-3") == 1.0e-3  # YAML 1.1 loads 1e-3 (no dot) as a string
    assert validate_value("drive.substeps", "20") == 20
    assert validate_value("drive.substeps", 20.0) == 20
    assert isinstance(validate_value("drive.substeps", 20.0), int)
    assert validate_value("drive.R_A", 3) == 3.0
    assert isinstance(validate_value("drive.R_A", 3), float)
    for text, value in (("true", True), ("False", False), ("1", True), ("no", False)):
        assert validate_value("friction.enabled", text) is value
    assert validate_value("control.Kp_table_xd", "[1e-4, 1e-2, 1]") == [1e-4, 1e-2, 1.0]


def test_table_entries_are_checked_one_by_one() -> None:
    with pytest.raises(ConfigError) as info:
        validate_value("control.Kp_table_gain", [16.0, -1.0])
    assert_names(info, "control.Kp_table_gain", "-1.0", "(0, inf) V/rad")


def test_table_length_mismatch_is_refused() -> None:
    with pytest.raises(ConfigError) as info:
        ControlParams(Kp_table_xd=(1e-4, 1e-2, 1.0), Kp_table_gain=(16.0, 1.0))
    assert_names(info, "control.Kp_table_gain", "2 entries", "control.Kp_table_xd", "3")
    with pytest.raises(ConfigError):
        Config.from_values({"control.Kp_table_xd": [1e-4, 1e-2, 1.0]})


def test_table_scales_must_increase() -> None:
    with pytest.raises(ConfigError) as info:
        ControlParams(Kp_table_xd=(1.0, 1e-4), Kp_table_gain=(1.0, 16.0))
    assert_names(info, "control.Kp_table_xd", "[1.0, 0.0001]", "strictly increasing")


def test_huge_integer_is_refused_as_out_of_range_not_an_overflow() -> None:
    """An integer beyond the float range is a ConfigError, not an OverflowError.

    A YAML integer too large for a float (e.g. 1 followed by 400 zeros) must be a ConfigError, not an
    OverflowError escaping as a traceback (schema.validate_value calls float(value) unguarded).
    """
    with pytest.raises(ConfigError) as info:
        validate_value("drive.R_A", 10**400)
    assert_names(info, "drive.R_A")


def test_parse_set_reads_key_value_pairs() -> None:
    got = parse_set(["drive.R_A=2.5", " friction.enabled = false", "control.Kp_table_xd=[1e-4, 1]"])
    assert got == {"drive.R_A": 2.5, "friction.enabled": False, "control.Kp_table_xd": [1e-4, 1.0]}


@pytest.mark.parametrize(
    ("item", "parts"),
    [
        ("drive.R_A", ("--set", "'drive.R_A'", "key=value")),
        ("drive.R_A=0", ("drive.R_A", "0.0")),
        ("drive.Ra=2", ("drive.Ra", "drive.R_A")),
    ],
)
def test_parse_set_refuses_bad_items(item: str, parts: tuple[str, ...]) -> None:
    with pytest.raises(ConfigError) as info:
        parse_set([item])
    assert_names(info, *parts)


def test_resolve_fills_defaults_and_validates_overrides() -> None:
    values = resolve({"drive.R_A": "3"})
    assert values["drive.R_A"] == 3.0
    assert values["drive.J"] == SPECS["drive.J"].default
    with pytest.raises(ConfigError):
        resolve({"drive.R_A": -3})


# --- YAML files --------------------------------------------------------------------------------------------


def test_load_config_file_reads_nested_and_ros_parameter_files(tmp_path: Path) -> None:
    nested = tmp_path / "nested.yaml"
    nested.write_text("drive:\n  R_A: 2.5\nfriction:\n  enabled: false\n  vs: 1e-1\n", encoding="utf-8")
    assert load_config_file(nested) == {"drive.R_A": 2.5, "friction.enabled": False, "friction.vs": 0.1}
    ros = tmp_path / "ros.yaml"
    ros.write_text(
        "/**:\n  ros__parameters:\n    drive:\n      J: 3.0e-4\n    control.rate_hz: 500.0\n", encoding="utf-8"
    )
    assert load_config_file(ros) == {"drive.J": 3.0e-4, "control.rate_hz": 500.0}
    empty = tmp_path / "empty.yaml"
    empty.write_text("", encoding="utf-8")
    assert load_config_file(empty) == {}


@pytest.mark.parametrize(
    ("text", "parts"),
    [
        ("drive:\n  R_A: 0\n", ("drive.R_A", "0.0", "(0, inf) ohm")),
        ("drive:\n  R_a: 2\n", ("unknown parameter", "'drive.R_a'", "did you mean drive.R_A?")),
        ("drive:\n  R_A: abc\n", ("drive.R_A", "'abc'", "wrong type")),
        ("friction:\n  vs: .nan\n", ("friction.vs", "nan")),
        ("drive: [1, 2\n", ("invalid YAML", "line")),
        ("- 1\n- 2\n", ("mapping",)),
    ],
)
def test_load_config_file_errors_name_the_file(tmp_path: Path, text: str, parts: tuple[str, ...]) -> None:
    path = tmp_path / "bad.yaml"
    path.write_text(text, encoding="utf-8")
    with pytest.raises(ConfigError) as info:
        load_config_file(path)
    assert_names(info, str(path), *parts)


def test_load_config_file_missing_or_unreadable_names_the_file(tmp_path: Path) -> None:
    missing = tmp_path / "nope.yaml"
    with pytest.raises(ConfigError) as info:
        load_config_file(missing)
    assert_names(info, str(missing), "cannot read")
    with pytest.raises(ConfigError) as info2:
        load_config_file(tmp_path)  # a directory: unreadable as a file even for root
    assert_names(info2, str(tmp_path), "cannot read")


def test_every_period_check_is_the_one_check() -> None:
    import inspect

    from dc_servo_friction.core import drive, filters, kernel, lugre, reference, timing

    message = r"dt_s = 0.0 is out of range: expected a finite period > 0 s"
    for call in (
        lambda: kernel.check_period(0.0),
        lambda: drive.DcDrive(DriveParams(), FrictionParams(), 0.0),
        lambda: filters.QFilter(1e-3, 0.0),
        lambda: filters.tustin_tf([1.0], [1.0, 1.0], 0.0),
        lambda: lugre.LuGreObserver(FrictionParams(), 0.0),
        lambda: reference.sample(ReferenceParams(), 1e-3, 0.0),
        lambda: timing.period_ns(0.0),
    ):
        with pytest.raises(ValueError, match=message):
            call()
    for module in (drive, filters, lugre, reference, timing):
        assert "math.isfinite(dt_s)" not in inspect.getsource(module), module.__name__
    with pytest.raises(ValueError, match="dt_s = nan"):
        kernel.check_period(math.nan)


def test_with_values_builds_what_from_values_builds_or_refuses_alike() -> None:
    """A live set rebuilds only the changed groups (Config.with_values); the result is from_values' own."""
    rng = random.Random(3)
    base_values = defaults()
    base = Config.from_values(base_values)
    groups = {f.name for f in dataclasses.fields(Config)}
    keys = [k for k, s in SPECS.items() if k.partition(".")[0] in groups and type(s.default) is float]
    built = refused = 0
    for _ in range(300):
        changes: dict[str, Value] = {
            k: float(str(base_values[k])) * rng.choice([0.5, 0.9, 1.1, 2.0, -1.0, 0.0])
            for k in rng.sample(keys, rng.randint(1, 3))
        }
        try:
            whole = Config.from_values({**base_values, **changes})
        except ConfigError as exc:
            refused += 1
            with pytest.raises(ConfigError) as caught:
                base.with_values(changes)
            if len(changes) == 1:  # several bad keys: each names the first it checks
                assert str(caught.value) == str(exc)
            continue
        built += 1
        assert base.with_values(changes) == whole
    assert built > 50 and refused > 50, (built, refused)
    assert base.with_values({"timing.command_timeout": 0.5}) == base  # node-only keys are not the experiment's
