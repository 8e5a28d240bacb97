"""A run folder written as the run goes (report/run_stream.py): the same files as a run recorded in
memory and written at once, at the physics rate or at a chosen record rate, with the plots drawn
from a bounded number of samples (issue 13, item 2)."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest
from click.testing import CliRunner
from run_files import read_mcap

from mass_fleet.cli import main
from mass_fleet.config import parse_scenario
from mass_fleet.report.flight_log import sample_indices
from mass_fleet.report.results import read_trajectory_csv, result_document, write_trajectory_csv
from mass_fleet.report.run_output import write_sim_outputs
from mass_fleet.report.run_stream import RecordRateError, RunRecorder, record_rate_hz
from mass_fleet.report.thinning import EvenThinning, take
from mass_fleet.sim.simulator import Trajectory, simulate

SCENARIO_YAML = """
name: stream_line
run: {dt_s: 0.05, control_rate_hz: 10, duration_s: 30, stop_at_capture: STOP, capture_radius_m: 1.05, seed: 3}
source:
  gaussians:
    - {amplitude: 20.0, sigma_x_m: 20.0, sigma_y_m: 20.0}
  start_m: [30.0, 0.0]
  speed_m_s: 0.0
  sensor_noise: 0.02
obstacles:
  - {name: Fixed, centre_m: [15.0, 6.0], radius_m: 2.0}
  - {name: Mover, centre_m: [22.0, -10.0], radius_m: 1.5, velocity_m_s: [0.0, 0.4], end_m: [22.0, -4.0]}
fleet:
  formation_m: [[0.0, 0.0], [-2.0, 2.0], [-2.0, -2.0]]
  start_m: [0.0, 0.0]
  edges: [[1, 2], [1, 3], [2, 3]]
control:
  gains: {k_F: 0.5, k_v: 6.0, k_rep: 0.01, k_r: 1.0, gamma: 0.5, beta: 1.0}
  avoidance: {method: mapf}
  shrink: {zeta: 0.5}
"""


def _scenario(stop: bool):
    return parse_scenario(SCENARIO_YAML.replace("STOP", "true" if stop else "false"))


def _streamed(scenario, out: Path, record_rate: float | None = None, plots: bool = False):
    with RunRecorder(scenario, out, record_rate, plots=plots) as recorder:
        batch = simulate(scenario, recorder=recorder)
        recorder.finish(result_document(scenario, "sim", batch.figures[0]))
    return batch


def _mcap_messages(path: Path) -> list[tuple[str, int, int, bytes]]:
    from mcap.reader import make_reader

    with path.open("rb") as fh:
        return [(c.topic, m.log_time, m.sequence, m.data)
                for _, c, m in make_reader(fh).iter_messages(log_time_order=False)]


@pytest.mark.parametrize("stop", [True, False], ids=["stops-at-capture", "flies-the-duration"])
def test_that_a_run_streamed_chunk_by_chunk_writes_the_files_of_the_run_written_at_once(stop, tmp_path) -> None:
    # given a run recorded in memory and written at once, and the same run streamed a second at a time
    scenario = _scenario(stop)
    whole = simulate(scenario, record=True)
    write_sim_outputs(scenario, whole, tmp_path / "whole", plots=False)
    write_trajectory_csv(tmp_path / "reference.csv", whole.trajectory)  # the whole-array writer
    streamed = _streamed(scenario, tmp_path / "streamed")
    # then the figures are the same bits, and the run ended where expected
    assert streamed.figures[0] == whole.figures[0]
    assert streamed.trajectory is None
    assert whole.figures[0].reached and (whole.figures[0].duration_s < 30.0) == stop
    # and every data file is the same bytes, run.mcap the same messages in the same order
    for name in ("trajectory.csv", "trajectory_wide.csv", "result.json"):
        assert (tmp_path / "streamed" / name).read_bytes() == (tmp_path / "whole" / name).read_bytes(), name
    assert (tmp_path / "streamed" / "trajectory.csv").read_bytes() == (tmp_path / "reference.csv").read_bytes()
    messages = _mcap_messages(tmp_path / "streamed" / "run.mcap")
    assert messages == _mcap_messages(tmp_path / "whole" / "run.mcap")
    times = [t for _, t, _, _ in messages]
    assert times == sorted(times) and len(messages) > 1000
    # and the temporary spools are gone
    assert sorted(p.name for p in (tmp_path / "streamed").iterdir()) == [
        "result.json", "run.mcap", "trajectory.csv", "trajectory_wide.csv"]


def test_that_the_record_rate_keeps_the_first_sample_of_every_period_and_the_last(tmp_path) -> None:
    # given the run at its physics rate (20 Hz) and at 3 Hz
    scenario = _scenario(stop=True)
    whole = simulate(scenario, record=True)
    write_sim_outputs(scenario, whole, tmp_path / "whole", plots=False)
    slow = _streamed(scenario, tmp_path / "slow", record_rate=3.0)
    # then the figures do not depend on the record rate
    assert slow.figures[0] == whole.figures[0]
    # and trajectory.csv holds the rows of the first sample of every third of a second, and of the last
    full = (tmp_path / "whole" / "trajectory.csv").read_text().splitlines()
    agents = scenario.fleet.agent_count
    expected = sample_indices(whole.trajectory.t_s, 1.0 / 3.0)
    assert expected[-1] == len(whole.trajectory.t_s) - 1 and 0 < len(expected) < len(whole.trajectory.t_s) / 6
    rows = [full[0]] + [full[1 + k * agents + i] for k in expected for i in range(agents)]
    assert (tmp_path / "slow" / "trajectory.csv").read_text().splitlines() == rows
    wide = (tmp_path / "whole" / "trajectory_wide.csv").read_text().splitlines()
    assert (tmp_path / "slow" / "trajectory_wide.csv").read_text().splitlines() == [wide[0]] + [wide[1 + k] for k in expected]
    # and run.mcap's control ticks are the first of every record period (the 10 Hz ticks at 3 Hz)
    run = read_mcap(tmp_path / "slow" / "run.mcap")
    ticks = [m["tick"] for _, m in run.messages["/agent1/control"]]
    flown = len(whole.ticks.accel_m_s2)
    bins = np.floor(np.round(np.arange(flown) * 0.1, 9) / (1.0 / 3.0) + 1e-6)
    assert ticks == np.flatnonzero(np.concatenate([[True], bins[1:] > bins[:-1]])).tolist()
    assert 0 < len(ticks) < flown / 2
    assert [m["t_s"] for _, m in run.messages["/formation"]] == [round(whole.trajectory.t_s[k], 6) for k in expected]
    assert not run.problems
    # and the warnings of silent agents are judged on every tick, not on the recorded ones
    assert not [m for _, m in run.messages["/log"] if "no control tick" in m["message"]]


def test_that_a_record_rate_out_of_range_is_refused_in_one_line(tmp_path) -> None:
    assert record_rate_hz(None, 0.01) == 100.0
    assert record_rate_hz("25", 0.01) == 25.0
    for bad, why in [("0", "positive"), ("-3", "positive"), ("nan", "positive"), ("inf", "positive"),
                     ("ten", "not a number"), ("100.5", "above the physics rate, 100 Hz")]:
        with pytest.raises(RecordRateError, match=why):
            record_rate_hz(bad, 0.01)
    scenario_file = tmp_path / "s.yaml"
    scenario_file.write_text(SCENARIO_YAML.replace("STOP", "true"))
    done = CliRunner().invoke(main, ["sim", str(scenario_file), "--out", str(tmp_path / "out"), "--no-plots",
                                     "--record-rate", "50"])
    assert done.exit_code == 1
    assert done.output.strip().splitlines() == [
        "mass-fleet: --record-rate 50: above the physics rate, 20 Hz (run.dt_s = 0.05); at most 20"]
    assert not (tmp_path / "out").exists()  # refused before the run


def test_that_sim_records_the_record_rate_in_result_json(tmp_path) -> None:
    scenario_file = tmp_path / "s.yaml"
    scenario_file.write_text(SCENARIO_YAML.replace("STOP", "true"))
    for rate, expected in ((None, 20.0), ("4", 4.0)):
        out = tmp_path / f"out-{rate}"
        args = ["sim", str(scenario_file), "--out", str(out), "--no-plots", "--no-mcap"]
        done = CliRunner().invoke(main, args + ([] if rate is None else ["--record-rate", rate]))
        assert done.exit_code == 0, done.output
        result = json.loads((out / "result.json").read_text())
        assert result["record_rate_hz"] == expected
        assert list(result)[-2:] == ["record_rate_hz", "provenance"]


def _line(samples: int) -> Trajectory:
    t = np.arange(samples) * 0.01
    pos = np.stack([t, -t], axis=-1)[:, None, :]
    return Trajectory(t, pos, pos * 0, np.ones(samples), np.zeros((samples, 2)), np.zeros((samples, 0, 2)))


@pytest.mark.parametrize("samples", [1, 7, 1000, 1001, 4096, 123_457])
def test_that_even_thinning_keeps_a_bounded_evenly_spaced_subset_with_the_first_and_last(samples) -> None:
    # given a trajectory fed in blocks of uneven sizes
    full = _line(samples)
    thinning = EvenThinning(1000)
    rng = np.random.default_rng(samples)
    first = 0
    while first < samples:
        size = int(rng.integers(1, 3000))
        thinning.feed(take(full, slice(first, first + size)))
        first += size
    kept = thinning.result()
    # then it is every stride-th sample (every one while they fit) and the last, at most 1001
    index = np.round(kept.t_s / 0.01).astype(int)
    assert index[0] == 0 and index[-1] == samples - 1
    assert len(index) <= 1001
    stride = 1 if samples <= 1000 else thinning.stride
    body = index[:-1] if (samples - 1) % stride else index
    assert np.array_equal(body, np.arange(0, samples, stride))
    assert samples <= 1000 or len(index) > 500  # not thinned further than it must
    assert np.array_equal(kept.positions_m[:, 0, 0], full.positions_m[index, 0, 0])


def test_that_plot_reads_a_long_trajectory_back_thinned(tmp_path) -> None:
    # given a trajectory.csv of 30 000 samples of 2 agents
    samples = 30_000
    t = np.arange(samples) * 0.01
    pos = np.stack([np.stack([t, t], -1), np.stack([t, -t], -1)], axis=1)
    write_trajectory_csv(tmp_path / "t.csv", Trajectory(t, pos, pos * 0, np.ones(samples), pos[:, 0], np.zeros((samples, 0, 2))))
    # when it is read back for plotting
    back = read_trajectory_csv(tmp_path / "t.csv", lambda x: np.array([[x, 0.0]]), max_samples=2000)
    # then at most 2001 evenly spaced samples come back, the first and the last among them, agents intact
    assert 1000 < len(back.t_s) <= 2001
    assert back.t_s[0] == 0.0 and back.t_s[-1] == pytest.approx(t[-1])
    assert np.allclose(back.positions_m[:, 1, 1], -back.t_s) and np.allclose(back.positions_m[:, 0, 1], back.t_s)
    assert np.allclose(np.diff(back.t_s)[:-1], np.diff(back.t_s)[0])
    assert back.obstacle_centres_m.shape == (len(back.t_s), 1, 2)
    assert np.allclose(back.obstacle_centres_m[:, 0, 0], back.t_s)
