"""A PX4 SIH run judged on SIH's truth beside its EKF (mass_fleet/report/px4_truth.py).

Fixtures, recorded from real PX4 SIH runs on this machine (docs/autopilots.md, "The 4-agent
residual: estimator or not"): ``px4-sih-agent1-release.ulg``, agent 1's ulog around the release
cut to its two topics (8 estimates, 3 truths); ``px4-truth-run/``, the end of a 4-agent run
(tests/report/fixtures/record_px4_truth.py r2 17.2 21.2) whose EKF reached the source at 18.24 s
while SIH's truth was still 1.19 m from it.
"""

from __future__ import annotations

import json
from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest

from helpers import REPO
from mass_fleet.config import build, load_scenario
from mass_fleet.report import px4_truth as pt

FIXTURES = Path(__file__).resolve().parent / "fixtures"
RUN = FIXTURES / "px4-truth-run"
ULOG = FIXTURES / "px4-sih-agent1-release.ulg"
SMALL = REPO / "tests" / "system" / "small_fleet.yaml"
FULL_LOG_OFFSETS_S = [26.0820, 25.7745, 25.9035, 25.7860]
"""PX4's time at release per agent, fitted on the whole flight and the full-rate ulogs of that run."""


def scenario():
    return load_scenario(SMALL, ["fleet.altitude_m=4"])


def recorded_logs() -> list[pt.VehicleLog]:
    doc = json.loads((RUN / "series.json").read_text())

    def series(rows: list[list[float]]) -> pt.Series:
        a = np.array(rows)
        return pt.Series(a[:, 0], a[:, 1:3], a[:, 3:5])
    return [pt.VehicleLog(series(a["estimate"]), series(a["truth"]), tuple(a["estimate_origin_deg"]),
                          tuple(a["truth_origin_deg"]), a["boot_utc_s"])
            for _, a in sorted(doc["agents"].items(), key=lambda kv: int(kv[0]))]


def test_that_the_reader_takes_the_estimate_the_truth_and_their_origins_from_a_px4_ulog() -> None:
    log = pt.read_ulog(ULOG)
    # then both tracks are there, in seconds of PX4 time, north/east in metres
    assert len(log.estimate.t_s) == 8 and len(log.truth.t_s) == 3
    assert 31.2 <= log.estimate.t_s[0] < log.estimate.t_s[-1] <= 31.5
    assert log.estimate.pos_m[0] == pytest.approx([0.048946, 0.0], abs=0.05)
    assert np.all(np.abs(log.truth.pos_m) < 0.1) and log.truth.vel_m_s.shape == (3, 2)
    # and each origin is its own: the EKF's where its first GPS fix put it, SIH's its float32 home
    assert log.estimate_origin_deg[0] == pytest.approx(47.39774339, abs=1e-8)
    assert log.truth_origin_deg[0] == pytest.approx(47.39774323, abs=1e-8)
    assert log.boot_utc_s == pytest.approx(1797534184.708351)


def test_that_a_ulog_without_sih_truth_is_refused_naming_the_topic(tmp_path) -> None:
    from pyulog import ULog

    # given the ulog with its truth topic taken out
    ulog = ULog(str(ULOG))
    ulog._data_list = [d for d in ulog.data_list if d.name != pt.TRUTH]
    ulog.write_ulog(str(tmp_path / "no-truth.ulg"))
    # then the reader says what is missing
    with pytest.raises(pt.TruthError, match="logs no vehicle_local_position_groundtruth"):
        pt.read_ulog(tmp_path / "no-truth.ulg")


def test_that_the_clock_offset_is_found_where_the_track_was_shifted() -> None:
    # given agent 1's recorded estimate, seen by a world whose flight time is PX4's minus 43.3234 s
    est = recorded_logs()[0].estimate
    t = np.arange(0.0, 1.2, 0.02)
    spawn = np.array([1.0, -2.0])
    seen = spawn + est.at(t + 43.3234)[0]
    # then the fit finds that offset, with nothing left over
    offset, rms = pt.clock_offset_s(t, seen, est, spawn)
    assert offset == pytest.approx(43.3234, abs=pt.FINE_STEP_S)
    assert rms < 0.002


def test_that_an_estimate_biased_north_shows_the_bias_and_nothing_else() -> None:
    truth = recorded_logs()[0].truth
    estimate = replace(truth, pos_m=truth.pos_m + [0.3, 0.0])
    e = pt.error_stats(estimate, truth, truth.t_s[0], truth.t_s[-1])
    assert e.pos_mean_m == pytest.approx((0.3, 0.0), abs=1e-9) and e.pos_std_m == pytest.approx((0.0, 0.0), abs=1e-9)
    assert e.pos_rms_m == pytest.approx(0.3) and e.vel_rms_m_s == pytest.approx(0.0, abs=1e-9)


def test_that_a_truth_equal_to_the_estimate_is_judged_as_the_estimate() -> None:
    # given the recorded run with each vehicle's truth replaced by its own estimate
    logs = [replace(log, truth=log.estimate, truth_origin_deg=log.estimate_origin_deg) for log in recorded_logs()]
    c = pt.compare_logs(scenario(), RUN, logs)
    # then the two judgements agree, and no error is found
    assert c.truth.seeking_time_s == c.estimate.seeking_time_s is not None
    assert c.truth.formation_rms_final_m == pytest.approx(c.estimate.formation_rms_final_m, abs=1e-12)
    assert max(e.pos_rms_m for e in c.errors) == pytest.approx(0.0, abs=1e-12)


def test_that_the_recorded_run_reached_the_source_on_its_ekf_a_second_before_its_truth() -> None:
    c = pt.compare_logs(scenario(), RUN, recorded_logs())
    # then the run is judged as result.json judged it (18.24 s), on PX4's clock as the full logs put
    # it (the fixture's last 1.5 s at walking pace and 5 Hz pin the clock to a few hundredths; the
    # whole flight at full rate to a millisecond)
    assert c.reported.seeking_time_s == pytest.approx(18.24)
    assert c.offsets_s == pytest.approx(FULL_LOG_OFFSETS_S, abs=0.05)
    assert max(c.fit_rms_m) < 0.05
    # and the ulog's EKF gives the same capture, or the fixture's next tick (0.1 s apart)
    assert 18.24 - 1e-9 <= c.estimate.seeking_time_s <= 18.34 + 1e-9
    # but SIH had agent 1 still 1.19 m from the source: on truth it arrived only after the run's
    # end, while its companion held (the full logs say 19.10 s)
    assert c.leader_truth_distance_at_capture_m == pytest.approx(1.187, abs=0.02)
    assert c.truth.seeking_time_s is None
    assert c.truth_after_end is not None and c.truth_after_end.seeking_time_s == pytest.approx(19.10, abs=0.1)
    # because the EKF put it 0.1-0.3 m ahead, towards the source (north-east)
    lead = c.errors[0]
    assert 0.1 <= lead.pos_rms_m <= 0.3 and lead.pos_mean_m[0] > 0.05


def test_that_a_run_judged_on_the_stubs_truth_log_is_refused(tmp_path) -> None:
    (tmp_path / "truth.csv").write_text("t_s\n")
    with pytest.raises(pt.TruthError, match="stubs' truth log"):
        pt.compare_logs(scenario(), tmp_path, recorded_logs())


def test_that_the_command_names_a_folder_without_ulogs(tmp_path, capsys) -> None:
    from mass_fleet.report.px4_truth_report import main

    # given a run folder whose SITLs wrote no ulog
    (tmp_path / "run.json").write_text(json.dumps({"scenario": str(SMALL), "overrides": []}))
    assert main([str(tmp_path)]) == 1
    assert "agent 1's SITL wrote no ulog" in capsys.readouterr().err


def test_that_the_truth_is_placed_where_the_ekf_origin_is() -> None:
    # given SIH's origin 1 m north and 2 m east of the EKF's
    lat0, lon0 = 47.397742, 8.545594
    north, east = 1.0, 2.0
    truth_origin = (lat0 + np.degrees(north / pt.EARTH_RADIUS_M),
                    lon0 + np.degrees(east / (pt.EARTH_RADIUS_M * np.cos(np.radians(lat0)))))
    s = pt.Series(np.array([0.0, 1.0]), np.zeros((2, 2)), np.zeros((2, 2)))
    log = pt.VehicleLog(s, s, (lat0, lon0), truth_origin)
    # then its truth at its own origin is there in the EKF's frame
    assert log.truth_in_estimate_frame().pos_m[0] == pytest.approx([1.0, 2.0], abs=1e-6)
    assert build.vehicle_origins(scenario()).shape == (4, 2)


def test_that_the_tolerance_is_scenarios_realtime_one() -> None:
    from mass_fleet.report.px4_truth_report import within_tolerance

    # SCENARIOS.md: -1 % to +(1 % + 60 %/s x tau) of the simulator's 17.43 s
    assert within_tolerance(17.43 * 0.9901, 17.43, 0.0) and not within_tolerance(17.43 * 0.9899, 17.43, 0.0)
    assert within_tolerance(17.43 * 1.0699, 17.43, 0.1) and not within_tolerance(17.43 * 1.0701, 17.43, 0.1)
    assert not within_tolerance(None, 17.43, 0.1)


def test_that_the_report_row_and_plot_show_the_recorded_run(tmp_path) -> None:
    from mass_fleet.report.px4_truth_report import markdown_row, plot

    c = pt.compare_logs(scenario(), RUN, recorded_logs())
    row = markdown_row(c, 17.43)
    # then the row gives the telemetry's time, the truth's past the end, and agent 1's distance
    assert row.startswith("| px4-truth-run | - | 18.24 |") and "(past the end)" in row and "| 1.19 |" in row, row
    plot([c], 17.43, tmp_path / "truth.png")
    assert (tmp_path / "truth.png").read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"


def test_that_the_summary_gives_the_spread_each_way() -> None:
    from mass_fleet.report.px4_truth_report import summary

    # given three copies of the recorded run, one judged 1 s later on truth
    c = pt.compare_logs(scenario(), RUN, recorded_logs())
    later = replace(c, truth_after_end=replace(c.truth_after_end, seeking_time_s=c.truth_after_end.seeking_time_s + 1.0))
    lines = summary([c, c, later], 17.43)
    # then the truth's spread and how far it moved each run are there
    assert lines[0] == "3 runs against the simulator's 17.43 s"
    assert lines[1].startswith("telemetry (result.json): mean 18.24 s (+4.6 %), std 0.00 s")
    # (the fixture's 5 Hz truth puts it at 19.14 s, the full log at 19.10 s)
    assert "truth minus telemetry: mean +1.23 s" in lines[4] and "+0.90 to +1.90 s" in lines[4], lines[4]
    assert "approach rate r = -" in lines[5]  # three equal approaches: no correlation to give
