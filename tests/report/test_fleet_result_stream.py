"""A fleet run's truth log is read a block at a time (report/fleet_result.py), so ``up``'s memory
does not grow with the run: the figures and files are those of the log read whole, whatever the
blocks; a torn last line is dropped, a bad line named; and ``up --record-rate`` thins the files."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest
from test_run_logs import SCENARIO_YAML, _fake_fleet_run

from mass_fleet.agent import tick_log
from mass_fleet.config import build, parse_scenario
from mass_fleet.report import fleet_result
from mass_fleet.report.fleet_result import ResultError, read_truth_log, write_fleet_outputs


@pytest.fixture(scope="module")
def scenario():
    return parse_scenario(SCENARIO_YAML)


def _outputs(scenario, out: Path, **kwargs) -> tuple[dict, dict[str, bytes]]:
    figures, written = write_fleet_outputs(scenario, out, "lockstep", build.start_positions(scenario), plots=False,
                                           **kwargs)
    files = {p.name: p.read_bytes() for p in written if p.suffix in (".csv", ".mcap")}
    return json.loads((out / "result.json").read_text()), files


@pytest.mark.parametrize("block_rows", [7, 1000], ids=["7 rows (a sample split between blocks)", "1000 rows"])
def test_that_a_truth_log_read_in_blocks_gives_the_figures_and_files_of_one_read_whole(
        scenario, tmp_path: Path, monkeypatch: pytest.MonkeyPatch, block_rows: int) -> None:
    # given the same fleet run twice
    whole, blocks = tmp_path / "whole", tmp_path / "blocks"
    for out in (whole, blocks):
        (out / "logs").mkdir(parents=True)
        _fake_fleet_run(scenario, out)
    # when one is read in a single block and the other in blocks of a few rows (3 agents: samples
    # cut across blocks), its tick logs in blocks of as many rows and windows of 0.7 s
    for module, name in ((fleet_result, "CSV_BLOCK_ROWS"), (tick_log, "BLOCK_ROWS"), (fleet_result, "TICK_WINDOW_S")):
        monkeypatch.setattr(module, name, 10**9)
    result_whole, files_whole = _outputs(scenario, whole)
    monkeypatch.setattr(fleet_result, "CSV_BLOCK_ROWS", block_rows)
    monkeypatch.setattr(tick_log, "BLOCK_ROWS", block_rows)
    monkeypatch.setattr(fleet_result, "TICK_WINDOW_S", 0.7)
    result_blocks, files_blocks = _outputs(scenario, blocks)
    # then result.json, every CSV and run.mcap are the same bytes
    assert result_blocks == result_whole
    assert set(files_whole) == {"trajectory.csv", "trajectory_wide.csv", "run.mcap"}
    assert files_blocks == files_whole and files_whole["trajectory.csv"].count(b"\n") > 500


def test_that_a_torn_last_line_and_a_vehicle_missing_from_the_last_sample_are_dropped(tmp_path: Path) -> None:
    # given a truth log whose writer died while writing: vehicle 2's last row is cut short
    path = tmp_path / "truth.csv"
    rows = ["t_s,sysid,n_m,e_m,d_m,vn_m_s,ve_m_s,vd_m_s"]
    rows += [f"{t:.6f},{i},{t:.6f},0,0,1,0,0" for t in (0.0, 0.01, 0.02) for i in (1, 2)]
    path.write_text("\n".join(rows[:-1]) + "\n" + rows[-1][:9])
    # when it is read, then the two whole samples are kept and the torn one is dropped
    t, pos, _ = read_truth_log(path, 2)
    np.testing.assert_array_equal(t, [0.0, 0.01])
    assert pos.shape == (2, 2, 3)


def test_that_a_bad_line_in_a_truth_log_is_an_error_naming_the_file_and_its_lines(tmp_path: Path) -> None:
    path = tmp_path / "truth.csv"
    path.write_text("t_s,sysid,n_m,e_m,d_m,vn_m_s,ve_m_s,vd_m_s\n0.0,1,0,0,0,0,0,0\n0.0,2,zero,0,0,0,0,0\n")
    with pytest.raises(ResultError, match=r"truth\.csv: lines 2-3"):
        read_truth_log(path, 2)
    path.write_text("t_s,sysid,n_m,e_m,d_m,vn_m_s,ve_m_s,vd_m_s\n0.1,1,0,0,0,0,0,0\n0.0,1,0,0,0,0,0,0\n")
    with pytest.raises(ResultError, match="goes back in time"):
        read_truth_log(path, 1)


def test_that_a_record_rate_thins_a_fleet_runs_files_but_not_its_figures(scenario, tmp_path: Path) -> None:
    # given a fleet run whose truth is at 50 Hz
    every, thinned = tmp_path / "every", tmp_path / "thinned"
    for out in (every, thinned):
        (out / "logs").mkdir(parents=True)
        _fake_fleet_run(scenario, out)
    # when its outputs are written at every sample and at 5 Hz
    result_every, files_every = _outputs(scenario, every)
    result_thinned, files_thinned = _outputs(scenario, thinned, record_rate=5.0)
    # then the figures are the same, and trajectory.csv holds a tenth of the rows (and the run's last sample)
    assert result_thinned == result_every
    rows_every = files_every["trajectory.csv"].count(b"\n") - 1
    rows_thinned = files_thinned["trajectory.csv"].count(b"\n") - 1
    assert rows_thinned == pytest.approx(rows_every / 10, abs=2 * scenario.fleet.agent_count)
    assert files_thinned["trajectory.csv"].splitlines()[-1] == files_every["trajectory.csv"].splitlines()[-1]


def test_that_a_scale_recorded_where_it_changes_reads_as_the_scale_recorded_at_every_tick(scenario, tmp_path: Path) -> None:
    # given a fleet run whose leader shrank to 0.8 from tick 50 to tick 120, its world.json written
    # the old way (a scale per tick) and the way the world writes it now (where it changes)
    every, changes = tmp_path / "every", tmp_path / "changes"
    for out in (every, changes):
        (out / "logs").mkdir(parents=True)
        _fake_fleet_run(scenario, out)
    world = json.loads((every / "world.json").read_text())
    world["scale"] = [[t, 0.8 if 50 <= k < 120 else 1.0] for k, (t, _) in enumerate(world["scale"])]
    (every / "world.json").write_text(json.dumps(world))
    world["scale"] = [world["scale"][0], world["scale"][50], world["scale"][120]]
    (changes / "world.json").write_text(json.dumps(world))
    # when their outputs are written, then they are the same, the shrink in them
    result_every, files_every = _outputs(scenario, every)
    result_changes, files_changes = _outputs(scenario, changes)
    assert result_changes == result_every and files_changes == files_every
    assert result_every["min_scale"] == 0.8
