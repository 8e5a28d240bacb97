"""``mass-fleet``: the command line. Parsing and printing only; the work lives in the packages.

Every command turns our own errors (a bad scenario, a vehicle that refuses) into a clear message
and a non-zero exit, never a traceback.
"""

from __future__ import annotations

import sys
from collections.abc import Callable, Sequence
from functools import wraps
from pathlib import Path
from typing import Any, TypeVar

import click

from mass_fleet.errors import ConfigError, MassFleetError

F = TypeVar("F", bound=Callable[..., Any])


def _friendly_errors(func: F) -> F:
    @wraps(func)
    def wrapper(*args: Any, **kwargs: Any) -> Any:
        try:
            return func(*args, **kwargs)
        except ConfigError as exc:
            for line in exc.problems:
                click.echo(line, err=True)
            sys.exit(2)
        except MassFleetError as exc:
            click.echo(f"mass-fleet: {exc}", err=True)
            sys.exit(1)
        except KeyboardInterrupt:
            click.echo("mass-fleet: interrupted", err=True)
            sys.exit(130)

    return wrapper  # type: ignore[return-value]


set_option = click.option(
    "--set", "overrides", multiple=True, metavar="KEY.PATH=VALUE",
    help="Override a scenario value, e.g. --set control.shrink.zeta=1.0 (repeatable).",
)


@click.group(context_settings={"help_option_names": ["-h", "--help"]})
@click.version_option(package_name="mass-fleet")
def main() -> None:
    """Cooperative UAV swarms seeking a moving source: simulate, validate, fly a fleet."""


@main.command()
@click.argument("files", nargs=-1, required=True, type=click.Path(path_type=Path))
def validate(files: Sequence[Path]) -> None:
    """Check scenario files without running them."""
    from mass_fleet.config.loader import load_scenario, low_degree_warnings

    bad = 0
    for path in files:
        try:
            scenario = load_scenario(path)
        except ConfigError as exc:
            bad += 1
            for line in exc.problems:
                click.echo(line, err=True)
            continue
        click.echo(f"{path}: ok ({scenario.name}, {scenario.fleet.agent_count} agents)")
        for warning in low_degree_warnings(scenario):
            click.echo(f"{path}: warning: {warning}", err=True)
    sys.exit(1 if bad else 0)


@main.command()
@click.argument("scenario_file", type=click.Path(path_type=Path))
@click.option("--out", "out_dir", type=click.Path(path_type=Path), help="Output folder [default: runs/<scenario>-sim].")
@set_option
@click.option("--animate", is_flag=True, help="Also write run.gif.")
@_friendly_errors
def sim(scenario_file: Path, out_dir: Path | None, overrides: tuple[str, ...], animate: bool) -> None:
    """Run the in-process simulator and write result.json, trajectory.csv and plots."""
    from mass_fleet.config.loader import load_scenario
    from mass_fleet.report.console import print_summary, sim_progress
    from mass_fleet.report.run_output import write_sim_outputs
    from mass_fleet.sim.simulator import simulate

    scenario = load_scenario(scenario_file, overrides)
    out_dir = out_dir or Path("runs") / f"{scenario.name}-sim"
    with sim_progress(scenario) as progress:
        batch = simulate(scenario, record=True, progress=progress)
    written = write_sim_outputs(scenario, batch, out_dir, animate=animate)
    print_summary(scenario, "sim", batch.figures[0], written)


@main.command()
@click.argument("scenario_files", nargs=-1, required=True, type=click.Path(path_type=Path))
@set_option
@click.option("--markdown", is_flag=True, help="Print a Markdown table (for docs).")
@_friendly_errors
def table(scenario_files: Sequence[Path], overrides: tuple[str, ...], markdown: bool) -> None:
    """Run scenarios and print the paper's Table 2 beside ours."""
    from mass_fleet.config.loader import load_scenario
    from mass_fleet.report.table import print_table2
    from mass_fleet.sim.simulator import simulate

    rows = []
    for path in scenario_files:
        scenario = load_scenario(path, overrides)
        rows.append((scenario, simulate(scenario).figures[0]))
    print_table2(rows, markdown=markdown)


@main.command()
@click.argument("scenario_file", type=click.Path(path_type=Path))
@click.option("--seeds", type=click.IntRange(min=1), required=True, help="Number of runs (seeds seed..seed+N-1).")
@set_option
@click.option("--out", "out_dir", type=click.Path(path_type=Path), help="Output folder [default: runs/<scenario>-sweep].")
@click.option("--threads", type=click.IntRange(min=1), default=None, help="Cores to use [default: all].")
@_friendly_errors
def sweep(scenario_file: Path, seeds: int, overrides: tuple[str, ...], out_dir: Path | None, threads: int | None) -> None:
    """Monte-Carlo over seeds, all runs in one vectorised simulation; writes sweep.json."""
    from mass_fleet.config.loader import load_scenario
    from mass_fleet.report.console import sim_progress
    from mass_fleet.report.sweep import print_sweep, sweep_document, write_sweep
    from mass_fleet.sim.simulator import simulate

    scenario = load_scenario(scenario_file, overrides)
    first = scenario.run.seed
    with sim_progress(scenario, runs=seeds) as progress:
        batch = simulate(scenario, seeds=range(first, first + seeds), progress=progress, threads=threads)
    document = sweep_document(scenario, batch, overrides)
    out_dir = out_dir or Path("runs") / f"{scenario.name}-sweep"
    path = write_sweep(out_dir, document)
    print_sweep(document, path)


if __name__ == "__main__":  # pragma: no cover
    main()
