"""Sweep specs: grids and samples parse to the documented points, the same seed gives the same draws."""

from __future__ import annotations

import pytest

from dc_servo_friction.sweep.spec import SweepError, build, expand, parse_grid, parse_sample, run_id


def test_range_grid_includes_both_ends() -> None:
    grid = parse_grid("drive.R_A=1.6:2.4:5")
    assert grid.key == "drive.R_A"
    assert grid.values == pytest.approx((1.6, 1.8, 2.0, 2.2, 2.4), abs=1e-15)


def test_list_grid_keeps_the_parameter_type() -> None:
    assert parse_grid("compensation.tau_q=0.25e-3,0.5e-3,1e-3").values == (0.25e-3, 0.5e-3, 1e-3)
    assert parse_grid("drive.substeps=5,10").values == (5, 10)
    assert parse_grid("compensation.u_hat_source=measured,command").values == ("measured", "command")


def test_grid_points_are_the_full_product_and_validated() -> None:
    spec = build(
        ["drive.R_A=1.6:2.4:2", "friction.Fs=0.02,0.025,0.03,0.035"], [], n=None, seed=0, modes=["none"], base={}
    )
    points = expand(spec)
    assert len(points) == 8
    assert [p.index for p in points] == list(range(8))
    assert {(p.swept["drive.R_A"], p.swept["friction.Fs"]) for p in points} == {
        (r, f) for r in (1.6, 2.4) for f in (0.02, 0.025, 0.03, 0.035)
    }


def test_same_seed_gives_the_same_samples_and_ids() -> None:
    args = dict(n=20, modes=["none"], base={"reference.duration": 0.2})
    a = expand(build([], ["friction.Fs=uniform:0.02:0.04", "drive.J=normal:2e-4:1e-5"], seed=7, **args))  # type: ignore[arg-type]
    b = expand(build([], ["friction.Fs=uniform:0.02:0.04", "drive.J=normal:2e-4:1e-5"], seed=7, **args))  # type: ignore[arg-type]
    c = expand(build([], ["friction.Fs=uniform:0.02:0.04", "drive.J=normal:2e-4:1e-5"], seed=8, **args))  # type: ignore[arg-type]
    assert [p.swept for p in a] == [p.swept for p in b]
    assert [run_id(p, "none") for p in a] == [run_id(p, "none") for p in b]
    assert [p.swept for p in a] != [p.swept for p in c]
    fs = [float(p.swept["friction.Fs"]) for p in a]  # type: ignore[arg-type]
    assert all(0.02 <= v < 0.04 for v in fs)
    assert len(set(fs)) == 20


def test_grid_times_samples() -> None:
    spec = build(["drive.R_A=2.0,2.2"], ["friction.Fs=uniform:0.02:0.04"], n=3, seed=0, modes=["none"], base={})
    points = expand(spec)
    assert len(points) == 6
    # every grid value runs the same draws
    assert [p.swept["friction.Fs"] for p in points[:3]] == [p.swept["friction.Fs"] for p in points[3:]]


def test_run_id_depends_on_mode_and_values() -> None:
    spec = build(["drive.R_A=2.0,2.2"], [], n=None, seed=0, modes=["none"], base={})
    p0, p1 = expand(spec)
    ids = {run_id(p0, "none"), run_id(p0, "integral"), run_id(p1, "none")}
    assert len(ids) == 3


BAD = [
    ("grid", "drive.R_A", "expected KEY=SPEC"),
    ("grid", "drive.R_A=", "expected KEY=SPEC"),
    ("grid", "drive.RA=1:2:3", "unknown parameter 'drive.RA'"),
    ("grid", "drive.R_A=1:2", "expected START:STOP:COUNT"),
    ("grid", "drive.R_A=1:2:1", "COUNT = '1' must be an integer >= 2"),
    ("grid", "drive.R_A=1:2:x", "COUNT = 'x' must be an integer >= 2"),
    ("grid", "drive.R_A=1:2:2.5", "COUNT = '2.5' must be an integer >= 2"),
    ("grid", "drive.R_A=2:2:3", "START and STOP are equal"),
    ("grid", "drive.R_A=a:2:3", "'a' is not a number"),
    ("grid", "drive.R_A=-1:2:3", "drive.R_A = -1.0 is out of range"),
    ("grid", "drive.R_A=1,,2", "empty list item"),
    ("grid", "drive.R_A=1,1", "repeated value"),
    ("grid", "compensation.mode=none,integral", "compared with --compare"),
    ("sample", "friction.Fs=gauss:1:2", "expected uniform:A:B or normal:A:B"),
    ("sample", "friction.Fs=uniform:0.04:0.02", "expected LOW < HIGH"),
    ("sample", "friction.Fs=normal:0.03:0", "expected STD > 0"),
    ("sample", "friction.Fs=uniform:0.02", "expected uniform:A:B or normal:A:B"),
    ("sample", "drive.substeps=uniform:1:5", "not a real-valued parameter"),
    ("sample", "friction.Fs=uniform:0.02:inf", "not a finite number"),
]


@pytest.mark.parametrize(("kind", "text", "message"), BAD)
def test_bad_spec_is_refused_with_one_line(kind: str, text: str, message: str) -> None:
    parse = parse_grid if kind == "grid" else parse_sample
    with pytest.raises(SweepError) as info:
        parse(text)
    assert message in str(info.value)
    assert "\n" not in str(info.value)
    assert str(info.value).startswith(f"--{kind} {text!r}")


def test_a_point_that_breaks_a_cross_field_rule_is_refused() -> None:
    spec = build(["friction.Fc=0.02,0.05"], [], n=None, seed=0, modes=["none"], base={})
    with pytest.raises(SweepError, match=r"point 1 \(friction.Fc=0.05\): .*Fs"):
        expand(spec)


@pytest.mark.parametrize(
    ("grids", "samples", "n", "message"),
    [
        ([], [], None, "nothing to sweep"),
        (["drive.R_A=1,2", "drive.R_A=3,4"], [], None, "drive.R_A is swept twice"),
        ([], ["friction.Fs=uniform:0.02:0.04"], None, "--sample needs --n >= 1"),
        ([], ["friction.Fs=uniform:0.02:0.04"], 0, "--sample needs --n >= 1"),
        (["drive.R_A=1,2"], [], 5, "--n without --sample"),
    ],
)
def test_bad_sweep_is_refused(grids: list[str], samples: list[str], n: int | None, message: str) -> None:
    with pytest.raises(SweepError, match=message):
        build(grids, samples, n=n, seed=0, modes=["none"], base={})
