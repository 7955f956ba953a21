"""Where a bag is: a bag directory, its storage file, a `run --out` directory, a `simulate --out` directory."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
from bag_support import short_run, storage_file

from dc_servo_friction.bag.align import read_bag
from dc_servo_friction.bag.errors import BagError
from dc_servo_friction.bag.reader import RUN_BAG_DIR, read_messages, resolve_bag, resolve_bags
from dc_servo_friction.bag.writer import write_result_bag
from dc_servo_friction.cli.main import main


@pytest.fixture(scope="module")
def layout(tmp_path_factory: pytest.TempPathFactory) -> dict[str, Path]:
    """A run directory as `dc-servo run --out` writes it, and a directory of two bags as `simulate --out` does."""
    root = tmp_path_factory.mktemp("resolve")
    run = root / "run1"
    run.mkdir()
    (run / "logs").mkdir()
    (run / "logs" / "drive.log").write_text("peers up: starting\n")
    (run / "params.yaml").write_text("/**:\n  ros__parameters: {}\n")
    write_result_bag(short_run("inverse_model", 0.2), run / RUN_BAG_DIR)
    sim = root / "sim"
    sim.mkdir()
    for mode in ("none", "inverse_model"):
        write_result_bag(short_run(mode, 0.2), sim / f"paper_{mode}")
    (sim / "notes").mkdir()  # not a bag: skipped
    plain = root / "plain"
    plain.mkdir()
    (plain / "readme.txt").write_text("no bag here")
    return {"run": run, "bag": run / RUN_BAG_DIR, "sim": sim, "plain": plain}


def test_run_directory_resolves_to_its_bag(layout: dict[str, Path]) -> None:
    assert resolve_bags(layout["run"]) == [layout["bag"]]
    assert resolve_bag(str(layout["run"])) == layout["bag"]


def test_bag_directory_and_its_files_resolve_to_themselves(layout: dict[str, Path]) -> None:
    bag = layout["bag"]
    assert resolve_bag(bag) == bag
    file = storage_file(bag)
    assert file.suffix == ".mcap" and resolve_bag(file) == file
    assert resolve_bag(bag / "metadata.yaml") == bag


def test_run_directory_bag_directory_and_mcap_file_read_the_same_data(layout: dict[str, Path]) -> None:
    runs = [read_bag(p) for p in (layout["run"], layout["bag"], storage_file(layout["bag"]))]
    assert [r.path for r in runs] == [layout["bag"], layout["bag"], storage_file(layout["bag"])]
    for r in runs:
        assert r.stamp_ns.size == 201 and not r.truncated
        np.testing.assert_array_equal(r.stamp_ns, runs[0].stamp_ns)
        np.testing.assert_array_equal(r.signals["voltage"], runs[0].signals["voltage"])
        assert r.custom_data == runs[0].custom_data  # the bare file takes the metadata's custom_data
    assert len(read_messages(layout["run"]).messages) == len(read_messages(layout["bag"]).messages) > 0


def test_directory_of_bags_resolves_to_every_bag(layout: dict[str, Path]) -> None:
    sim = layout["sim"]
    assert resolve_bags(sim) == [sim / "paper_inverse_model", sim / "paper_none"]
    with pytest.raises(BagError, match=r"holds 2 bags \(paper_inverse_model, paper_none\): name one"):
        resolve_bag(sim)


def test_directory_of_run_directories_resolves_to_their_bags(layout: dict[str, Path]) -> None:
    assert resolve_bags(layout["run"].parent / "run1") == [layout["bag"]]
    found = resolve_bags(layout["run"].parent)
    assert layout["bag"] in found and layout["sim"] not in found


def test_non_bag_directory_error_lists_what_was_looked_for(layout: dict[str, Path]) -> None:
    plain = layout["plain"]
    with pytest.raises(BagError) as info:
        resolve_bags(plain)
    text = str(info.value)
    assert "\n" not in text and text.startswith(f"{plain}: not a bag")
    for wanted in ("metadata.yaml", "*.mcap", "*.db3", f"{plain / 'bag'}/", "run --out", "simulate --out"):
        assert wanted in text, wanted


def test_missing_path_and_unmatched_pattern(tmp_path: Path) -> None:
    with pytest.raises(BagError, match=r"no such file or directory$"):
        resolve_bag(tmp_path / "missing")
    with pytest.raises(BagError, match="a pattern the shell matched to nothing"):
        resolve_bag(tmp_path / "*.mcap")


def test_other_file_is_not_a_bag(tmp_path: Path) -> None:
    (tmp_path / "x.yaml").write_text("a: 1\n")
    with pytest.raises(BagError, match="not a bag"):
        resolve_bag(tmp_path / "x.yaml")


@pytest.mark.parametrize("which", ["run", "bag", "file"])
def test_analyze_and_replay_take_a_run_directory_bag_directory_or_file(
    which: str, layout: dict[str, Path], capsys
) -> None:
    path = storage_file(layout["bag"]) if which == "file" else layout[which]
    assert main(["analyze", str(path), "--quiet"]) == 0
    assert "mode inverse_model" in capsys.readouterr().out
    assert main(["replay", str(path)]) == 0
    assert "replayed 201 commands" in capsys.readouterr().out


def test_analyze_reads_every_bag_of_a_simulate_directory(layout: dict[str, Path], capsys) -> None:
    assert main(["analyze", str(layout["sim"]), "--quiet"]) == 0
    out = capsys.readouterr().out
    assert "mode none" in out and "mode inverse_model" in out and "RMS vs none" in out


@pytest.mark.parametrize("command", ["analyze", "replay", "play"])
def test_commands_refuse_a_non_bag_directory_in_one_line(command: str, layout: dict[str, Path], capsys) -> None:
    assert main([command, str(layout["plain"])]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and err.startswith(f"dc-servo {command}: error: {layout['plain']}: not a bag")


@pytest.mark.parametrize("command", ["replay", "play"])
def test_single_bag_commands_name_the_bags_of_a_directory(command: str, layout: dict[str, Path], capsys) -> None:
    assert main([command, str(layout["sim"])]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "holds 2 bags (paper_inverse_model, paper_none)" in err
