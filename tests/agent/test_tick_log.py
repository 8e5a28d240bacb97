"""The companion's tick log: one row per tick, read back with the csv module and its reader; a restart appends."""

from __future__ import annotations

import csv
import math
from pathlib import Path

from mass_fleet.agent.tick_log import TickLog, read_tick_log


def test_that_each_tick_is_a_row_and_a_restarted_companion_appends_to_its_predecessors(tmp_path: Path) -> None:
    path = tmp_path / "logs" / "agent-2.ticks.csv"
    # given a companion with neighbours 1 and 3 that logs two ticks, neighbour 3 silent at the first
    log = TickLog(path, [1, 3])
    log.record(0.0, 0, "run", (1.0, 2.0), (0.5, -0.5), (0.25, 0.125), (0.5025, -0.49875), 1.0, 1, [0.0, None])
    log.record(0.01, 1, "run", (1.005, 1.995), (0.5025, -0.49875), (0.0, 0.0), (0.5025, -0.49875), 0.9, 2, [0.0, 0.01])
    log.close()
    log.close()  # closing twice is harmless
    # when it is killed in the middle of a row and its successor logs one more tick
    with path.open("a") as fh:
        fh.write("0.020000,2,run,1.0")
    again = TickLog(path, [1, 3])
    again.record(0.02, 2, "run", (1.01, 1.99), (0.5, -0.5), (0.0, 0.0), (0.5, -0.5), 0.8, 2, [0.02, 0.0])
    again.close()
    # then the file has one header, the torn row alone on its line, and all three ticks
    with path.open(newline="") as fh:
        rows = [r for r in csv.DictReader(fh) if r["age_3_s"] is not None]
    assert path.read_text().count("t_s,") == 1
    assert path.read_text().splitlines()[3] == "0.020000,2,run,1.0"
    assert [r["tick"] for r in rows] == ["0", "1", "2"]
    assert rows[0]["age_3_s"] == "" and float(rows[1]["age_3_s"]) == 0.01
    assert (float(rows[0]["u_n_m_s2"]), float(rows[0]["sp_ve_m_s"]), rows[0]["neighbours_used"]) == (0.25, -0.49875, "1")
    assert (float(rows[2]["scale"]), rows[2]["phase"], float(rows[2]["n_m"])) == (0.8, "run", 1.01)
    # and read back, the torn row is left out and every field is where the header says
    ticks = read_tick_log(path)
    assert ticks.tick.tolist() == [0, 1, 2] and ticks.phase == ["run"] * 3
    assert ticks.velocity_setpoints_m_s.tolist() == [[0.5025, -0.49875], [0.5025, -0.49875], [0.5, -0.5]]
    assert ticks.neighbours_used.tolist() == [1, 2, 2] and ticks.scale.tolist() == [1.0, 0.9, 0.8]
    assert math.isnan(ticks.neighbour_ages_s[3][0]) and ticks.neighbour_ages_s[3][1:].tolist() == [0.01, 0.0]
    assert ticks.until(0.02).t_s.tolist() == [0.0, 0.01]


def test_that_numpy_values_are_written_as_the_digits_of_their_doubles(tmp_path: Path) -> None:
    """The node passes numpy arrays and scalars: each value is ``.6f`` of its double, whatever its type."""
    import numpy as np

    values = [1.2345675, -0.0, float(np.float32(0.1)), 3.0, 1e300, -5e-7, math.inf, math.nan, 0.25]
    pos, vel, accel = np.array(values[0:2]), np.array(values[2:4], dtype=np.float32), np.array(values[4:6])
    log = TickLog(tmp_path / "t.csv", [4, 5])
    log.record(np.float64(12.5), 7, "run", pos, vel, accel, (np.float64(values[6]), values[7]), np.float64(values[8]),
               2, [np.float64(0.0125), None])
    log.close()
    expected = ",".join([f"{12.5:.6f}", "7", "run", *(f"{float(v):.6f}" for v in (*pos, *vel, *accel, *values[6:9])),
                         "2", f"{0.0125:.6f}", ""])
    assert (tmp_path / "t.csv").read_text().splitlines()[1] == expected
