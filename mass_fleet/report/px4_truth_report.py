"""The tables and the plot of PX4 SIH runs judged on SIH's truth (report/px4_truth.py).

``python -m mass_fleet.report.px4_truth_report [--stop-at-capture] [--plot FILE] RUN_DIR...``
prints, per run, its three judgements (telemetry, the ulog's EKF, SIH's truth), agent 1's
approach, the companions' timing and each vehicle's EKF-minus-truth errors; then one markdown
row per run against the in-process simulator and SCENARIOS.md's realtime tolerance;
``--plot`` draws the seeking times and agent 1's last seconds (Agg, no pyplot).
"""

from __future__ import annotations

import sys
from collections.abc import Sequence
from pathlib import Path

import numpy as np

from mass_fleet.core.metrics import RunFigures
from mass_fleet.errors import MassFleetError
from mass_fleet.report import px4_truth as pt

TOLERANCE_LOW = -0.01
TOLERANCE_HIGH = 0.01
TOLERANCE_PER_AGE_S = 0.6
"""SCENARIOS.md, realtime without propagation: seeking time from -1 % to +(1 % + 60 %/s x tau)."""


def within_tolerance(t_s: float | None, sim_s: float, tau_s: float) -> bool:
    """Whether a seeking time is within SCENARIOS.md's realtime tolerance of the simulator's."""
    return t_s is not None and TOLERANCE_LOW * sim_s <= t_s - sim_s <= (TOLERANCE_HIGH + TOLERANCE_PER_AGE_S * tau_s) * sim_s


def _t(f: RunFigures) -> str:
    return "not reached" if f.seeking_time_s is None else f"{f.seeking_time_s:.2f}"


def format_comparison(c: pt.RunComparison) -> str:
    """The run's three judgements and, per agent, the estimator's errors (plain text)."""
    lines = [f"{c.run}",
             "judged on                 seeking time (s)  formation RMS final / max (m)  agent 1 / fleet edge O1.. (m)"]
    for name, f in (("telemetry (result.json)", c.reported), ("ulog EKF", c.estimate), ("SIH truth", c.truth)):
        edges = " ".join(f"{o.leader_min_edge_distance_m:.2f}/{o.fleet_min_edge_distance_m:.2f}" for o in f.obstacles)
        lines.append(f"{name:<25} {_t(f):>16}  {f.formation_rms_final_m:>13.3f} / {f.formation_rms_max_m:.3f}"
                     f"          {edges}")
    if c.truth_after_end is not None:
        lines.append(f"{'SIH truth, past the end':<25} {_t(c.truth_after_end):>16}  (the companions holding after "
                     f"{c.reported.duration_s:.2f} s)")
    if c.leader_truth_distance_at_capture_m is not None:
        lines.append(f"agent 1 from the source by SIH's truth at the reported capture: "
                     f"{c.leader_truth_distance_at_capture_m:.3f} m")
    if c.approach is not None:
        a = c.approach
        lines.append(f"agent 1's last {pt.APPROACH_S:g} s towards the source: EKF velocity {a.ekf_velocity_m_s:.3f} m/s, "
                     f"EKF position rate {a.ekf_position_rate_m_s:.3f} m/s, SIH truth {a.truth_m_s:.3f} m/s")
    if c.timing is not None:
        t = c.timing
        age = "-" if t.worst_neighbour_age_s is None else f"{t.worst_neighbour_age_s:.3f} s"
        lines.append(f"companions while flying: tick interval p99 {t.p99_interval_ms:.1f} ms, max {t.max_interval_ms:.1f} ms, "
                     f"{t.late_ticks} late (> 1.5 periods); worst neighbour age (tau) {age}")
    if c.tracking_rms_m is not None:
        lines.append("vehicle-to-reference rms (m): " + " ".join(f"{x:.2f}" for x in c.tracking_rms_m))
    lines.append("agent  PX4 t at release (s)  fit rms (m)  vs UTC boot (s)  EKF-truth pos mean N/E (m)  "
                 "std N/E (m)  rms/max (m)  vel rms/max (m/s)")
    for i, (off, fit, chk, e) in enumerate(zip(c.offsets_s, c.fit_rms_m, c.boot_check_s, c.errors, strict=True), start=1):
        boot = "-" if chk is None else f"{chk:+.3f}"
        lines.append(f"{i:>5}  {off:>20.4f}  {fit:>11.3f}  {boot:>15}  {e.pos_mean_m[0]:>+12.3f} / {e.pos_mean_m[1]:+.3f}"
                     f"  {e.pos_std_m[0]:.3f}/{e.pos_std_m[1]:.3f}  {e.pos_rms_m:.3f}/{e.pos_max_m:.3f}"
                     f"  {e.vel_rms_m_s:.3f}/{e.vel_max_m_s:.3f}")
    return "\n".join(lines)


def _pct(t_s: float | None, sim_s: float) -> str:
    return "-" if t_s is None else f"{100.0 * (t_s - sim_s) / sim_s:+.1f} %"


def truth_time(c: pt.RunComparison) -> tuple[float | None, bool]:
    """The seeking time on truth, and whether it came only past the run's end."""
    if c.truth.seeking_time_s is not None or c.truth_after_end is None:
        return c.truth.seeking_time_s, False
    return c.truth_after_end.seeking_time_s, True


MARKDOWN_HEADER = (
    "| run | tau (s) | telemetry (s) | ulog EKF (s) | SIH truth (s) | telemetry / truth vs sim | within tolerance: telemetry / truth "
    "| agent 1 truth distance at capture (m) | agent 1 approach: EKF v / EKF rate / truth (m/s) | EKF-truth pos rms (m) "
    "| EKF-truth vel rms (m/s) | formation RMS final: telemetry / truth (m) |\n"
    "|---|---:|---:|---:|---:|---|---|---:|---|---|---|---|")


def markdown_row(c: pt.RunComparison, sim_s: float) -> str:
    tau = None if c.timing is None else c.timing.worst_neighbour_age_s
    truth_s, late = truth_time(c)
    truth = "not reached" if truth_s is None else f"{truth_s:.2f}" + (" (past the end)" if late else "")
    ok = "-" if tau is None else "/".join("yes" if within_tolerance(t, sim_s, tau) else "no"
                                          for t in (c.reported.seeking_time_s, truth_s))
    a = c.approach
    approach = "-" if a is None else f"{a.ekf_velocity_m_s:.2f} / {a.ekf_position_rate_m_s:.2f} / {a.truth_m_s:.2f}"
    dist = "-" if c.leader_truth_distance_at_capture_m is None else f"{c.leader_truth_distance_at_capture_m:.2f}"
    pos = [e.pos_rms_m for e in c.errors]
    vel = [e.vel_rms_m_s for e in c.errors]
    return (f"| {c.run.name} | {'-' if tau is None else f'{tau:.3f}'} | {_t(c.reported)} | {_t(c.estimate)} | {truth} "
            f"| {_pct(c.reported.seeking_time_s, sim_s)} / {_pct(truth_s, sim_s)} | {ok} | {dist} | {approach} "
            f"| {min(pos):.2f}-{max(pos):.2f} | {min(vel):.2f}-{max(vel):.2f} "
            f"| {c.reported.formation_rms_final_m:.2f} / {c.truth.formation_rms_final_m:.2f} |")


def summary(comparisons: Sequence[pt.RunComparison], sim_s: float) -> list[str]:
    """The runs' spread judged each way, how far judging on truth moved each run, and what the
    telemetry's seeking time goes with (Pearson r over the runs)."""
    def line(name: str, xs: list[float]) -> str:
        a = np.array(xs)
        return (f"{name}: mean {a.mean():.2f} s ({100 * (a.mean() - sim_s) / sim_s:+.1f} %), std {a.std(ddof=1):.2f} s, "
                f"{a.min():.2f}-{a.max():.2f} s ({100 * (a.min() - sim_s) / sim_s:+.1f} % to {100 * (a.max() - sim_s) / sim_s:+.1f} %)")
    runs = [c for c in comparisons if c.reported.seeking_time_s is not None and c.estimate.seeking_time_s is not None
            and truth_time(c)[0] is not None]
    if len(runs) < 3:
        return []
    reported = [float(c.reported.seeking_time_s) for c in runs]  # type: ignore[arg-type]
    truth = [float(truth_time(c)[0]) for c in runs]  # type: ignore[arg-type]
    moved = np.array(truth) - np.array(reported)
    out = [f"{len(runs)} runs against the simulator's {sim_s:.2f} s",
           line("telemetry (result.json)", reported),
           line("ulog EKF", [float(c.estimate.seeking_time_s) for c in runs]),  # type: ignore[arg-type]
           line("SIH truth", truth),
           f"truth minus telemetry: mean {moved.mean():+.2f} s, std {moved.std(ddof=1):.2f} s, {moved.min():+.2f} to {moved.max():+.2f} s"]

    def r(xs: list[float], ys: list[float]) -> str:
        a, b = np.array(xs, dtype=float), np.array(ys, dtype=float)
        if not (np.isfinite(a).all() and np.isfinite(b).all()) or a.std() == 0 or b.std() == 0:
            return "-"
        return f"{float(np.corrcoef(a, b)[0, 1]):+.2f}"
    rate = [c.approach.ekf_position_rate_m_s if c.approach is not None else np.nan for c in runs]
    taus = [c.timing.worst_neighbour_age_s if c.timing is not None and c.timing.worst_neighbour_age_s is not None
            else np.nan for c in runs]
    late = [float(c.timing.late_ticks) if c.timing is not None else np.nan for c in runs]
    out.append(f"telemetry's seeking time against agent 1's approach rate r = {r(reported, rate)}, tau r = {r(reported, taus)}, "
               f"late ticks r = {r(reported, late)}; against truth minus telemetry r = {r(reported, list(moved))}")
    return out


def most_moved(comparisons: Sequence[pt.RunComparison]) -> int:
    """The run whose seeking time judging on truth moved most (the first if none moved)."""
    moved = [abs(t - c.reported.seeking_time_s) if (t := truth_time(c)[0]) is not None and c.reported.seeking_time_s is not None
             else 0.0 for c in comparisons]
    return int(np.argmax(moved))


def plot(comparisons: Sequence[pt.RunComparison], sim_s: float, path: Path, detail: int = 0) -> None:
    """Left: each run's seeking time on telemetry and on SIH's truth against the simulator's, with
    each run's tolerance; right: run ``detail``'s agent 1 from the source on its EKF and on truth."""
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.figure import Figure

    fig = Figure(figsize=(11, 4.2))
    FigureCanvasAgg(fig)
    left, right = fig.subplots(1, 2, gridspec_kw={"width_ratios": [1.3, 1]})
    x = np.arange(len(comparisons))
    for k, c in enumerate(comparisons):
        tau = c.timing.worst_neighbour_age_s if c.timing is not None and c.timing.worst_neighbour_age_s is not None else 0.0
        left.plot([k, k], [sim_s * (1 + TOLERANCE_LOW), sim_s * (1 + TOLERANCE_HIGH + TOLERANCE_PER_AGE_S * tau)],
                  color="0.8", lw=6, solid_capstyle="butt", label="realtime tolerance (tau of the run)" if k == 0 else None)
    reported = [np.nan if c.reported.seeking_time_s is None else c.reported.seeking_time_s for c in comparisons]
    truths = [truth_time(c) for c in comparisons]
    left.plot(x - 0.1, reported, "o", color="tab:blue", label="judged on the EKF (result.json)")
    left.plot(x + 0.1, [np.nan if t is None else t for t, _ in truths], "s", color="tab:red",
              label="judged on SIH's truth")
    for k, (t, late) in enumerate(truths):
        if late and t is not None:
            left.annotate("past the end", (k + 0.1, t), fontsize=7, xytext=(4, 0), textcoords="offset points")
    left.axhline(sim_s, color="black", lw=1, label=f"simulator {sim_s:.2f} s")
    left.set(xticks=x, xlabel="run", ylabel="seeking time [s]", title="4-agent run on PX4 SIH")
    left.set_xticklabels([c.run.name for c in comparisons])
    left.legend(fontsize=7, loc="upper left")
    left.grid(True, axis="y", lw=0.4, alpha=0.5)
    c = comparisons[detail]
    if c.tracks is not None and c.reported.seeking_time_s is not None:
        end = c.reported.seeking_time_s
        for traj, name, colour in ((c.tracks[0], "EKF", "tab:blue"), (c.tracks[1], "SIH truth", "tab:red")):
            k = traj.t_s >= end - 4.0
            right.plot(traj.t_s[k], np.hypot(*(traj.positions_m[k, 0] - traj.source_centres_m[k]).T), color=colour, label=name)
        right.axhline(1.0, color="black", lw=0.8, ls="--", label="capture radius")
        right.axvline(end, color="tab:blue", lw=0.8, ls=":", label=f"reported capture {end:.2f} s")
        right.axvline(c.reported.duration_s, color="0.5", lw=0.8, ls="-.", label="run's end (companions hold)")
        right.set(xlabel="flight time [s]", ylabel="agent 1 to the source [m]", title=f"{c.run.name}: agent 1's approach, EKF against SIH's truth")
        right.legend(fontsize=7)
        right.grid(True, lw=0.4, alpha=0.5)
    fig.tight_layout()
    fig.savefig(path, dpi=110)


def main(argv: Sequence[str] | None = None) -> int:
    """The command (module docstring)."""
    args = list(sys.argv[1:] if argv is None else argv)
    stop = "--stop-at-capture" in args
    args = [a for a in args if a != "--stop-at-capture"]
    out = None
    if "--plot" in args:
        k = args.index("--plot")
        if k + 1 >= len(args):
            print("--plot needs a file", file=sys.stderr)
            return 2
        out = Path(args[k + 1])
        del args[k:k + 2]
    if not args:
        print("usage: python -m mass_fleet.report.px4_truth_report [--stop-at-capture] [--plot FILE] RUN_DIR...",
              file=sys.stderr)
        return 2
    from mass_fleet.sim.simulator import simulate

    status, done, sims = 0, [], {}
    for run in args:
        try:
            c = pt.compare_run(Path(run), stop)
        except MassFleetError as exc:
            print(f"{run}: {exc}", file=sys.stderr)
            status = 1
            continue
        print(format_comparison(c), end="\n\n")
        scenario = pt.run_scenario(Path(run), stop)
        key = scenario.model_dump_json()
        if key not in sims:
            sims[key] = simulate(scenario).figures[0].seeking_time_s
        done.append((c, sims[key]))
    if done:
        print(MARKDOWN_HEADER)
        for c, sim_s in done:
            print(markdown_row(c, sim_s))
        print("\n".join(["", *summary([c for c, _ in done], done[0][1])]))
        if out is not None:
            runs = [c for c, _ in done]
            plot(runs, done[0][1], out, detail=most_moved(runs))
    return status


if __name__ == "__main__":
    sys.exit(main())
