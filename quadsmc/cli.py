"""The ``quadsmc`` command line.

A user's mistake (bad file, unknown name, invalid value) prints one message naming the field,
the value and what was expected, and exits with status 2 — never a traceback.
"""

from __future__ import annotations

import contextlib
import os
import sys
from pathlib import Path

import click

from quadsmc._version import __version__

__all__ = ["main", "cli"]

USER_ERRORS = (ValueError, TypeError, KeyError)


class UsageFailure(click.ClickException):
    """A user's mistake: printed as ``error: …`` and exit status 2."""

    exit_code = 2

    def show(self, file=None):
        click.echo(f"error: {self.message}", err=True)


@contextlib.contextmanager
def user_input(what: str = "", only=USER_ERRORS):
    """Turn a validation error raised while reading the user's input (or the errors ``only``
    names) into :class:`UsageFailure`."""
    try:
        yield
    except only as exc:
        msg = str(exc.args[0]) if isinstance(exc, KeyError) and exc.args else str(exc)
        raise UsageFailure(f"{what}{msg}") from None


def _progress(console=None, *columns):
    """A progress display that fits 80 columns: name, a 20-wide bar, then ``columns``
    (default: percent done and time left). Off when stderr is not a terminal."""
    from rich.console import Console
    from rich.progress import BarColumn, Progress, TextColumn, TimeRemainingColumn

    console = console or Console(stderr=True)
    columns = columns or (TextColumn("{task.percentage:>3.0f}%"), TimeRemainingColumn())
    return Progress(TextColumn("{task.description}"), BarColumn(bar_width=20), *columns,
                    transient=True, console=console,
                    disable=not (console.is_terminal or console.is_interactive))


def _campaign_progress(console=None):
    """The montecarlo bar: ``runs ━━━ done/total · N diverged · elapsed < left``."""
    from rich.progress import TextColumn, TimeElapsedColumn, TimeRemainingColumn

    return _progress(console, TextColumn("{task.completed:.0f}/{task.total:.0f}"),
                     TextColumn("· {task.fields[failures]} diverged ·"), TimeElapsedColumn(),
                     TextColumn("<"), TimeRemainingColumn())


def _warnings_to_stderr():
    """Show warnings as ``warning: …`` lines (no file and line of quadsmc's source)."""
    import warnings

    def show(message, category, filename, lineno, file=None, line=None):
        click.echo(f"warning: {message}", err=True)

    warnings.showwarning = show


class RunFailure(click.ClickException):
    """Not the user's mistake (a lost cluster): ``error: …`` and exit status 3, resumable."""

    exit_code = 3

    def show(self, file=None):
        click.echo(f"error: {self.message}", err=True)


def _set_budget(ctx, param, value):
    if value is not None:
        from quadsmc.limits import ENV_BUDGET, parse_size

        with user_input():
            parse_size(value)
        os.environ[ENV_BUDGET] = value  # read by every process of the run, Dask workers too
    return value


@click.group(context_settings={"help_option_names": ["-h", "--help"]})
@click.version_option(__version__, prog_name="quadsmc")
@click.option("--memory-budget", default=None, metavar="SIZE", expose_value=False,
              callback=_set_budget, is_eager=True,
              help="Largest allocation a run may make, e.g. 8GB (default: half the machine's "
                   "memory, or $QUADSMC_MEMORY_BUDGET); see docs/reliability.md.")
def cli():
    """Robust adaptive sliding-mode control of quadrotors (NN-FISMC, NN-BFTSMC and baselines)."""


@cli.command(short_help="Simulate one scenario; write results, metrics and a figure.")
@click.argument("scenario")
@click.option("--controller", "controller_name", default=None,
              help="Controller name (see `quadsmc controllers`); default: the scenario's. The "
                   "scenario's gain tables apply where NAME flies the same law; a table it "
                   "would drop is an error (docs/scenarios.md, \"The gains rule\").")
@click.option("--out", "out_dir", type=click.Path(file_okay=False, path_type=Path), default=None,
              help="Output folder (default runs/SCENARIO/CONTROLLER).")
@click.option("--batch", type=click.IntRange(min=1), default=1, show_default=True,
              help="Number of vehicles (uncertainty draws when the scenario's mode is uniform).")
@click.option("--plant", type=click.Choice(["quadsmc", "rotorpy"]), default="quadsmc",
              show_default=True, help="Plant: quadsmc's model (SPEC §2) or RotorPy's "
              "(docs/rotorpy.md; needs the rotorpy extra).")
@click.option("--vehicle", type=click.Choice(["hummingbird", "crazyflie"]), default=None,
              help="RotorPy vehicle, with --plant rotorpy (default: the scenario's [rotorpy] "
              "vehicle, hummingbird).")
@click.option("--wind", default=None, help="RotorPy wind, with --plant rotorpy (default: the "
              "scenario's [rotorpy] wind): none, "
              "constant:VX,VY,VZ, sinusoid:AX,AY,AZ,FX,FY,FZ[,PX,PY,PZ] or "
              "dryden:MX,MY,MZ,SX,SY,SZ[,ALT] (m/s, Hz, s, m).")
@click.option("--gains", "gain_mode", type=click.Choice(["auto", "paper"]), default=None,
              help="Base of the controller's gains: auto (vehicle-scaled, docs/actuators.md) or "
                   "paper (the laws' defaults); default: the scenario's (auto in rotors mode "
                   "and on RotorPy).")
@click.option("--all-signals", is_flag=True,
              help="Log every controller signal, not only those the metrics and figures read "
                   "(what quadsmc theory needs).")
def simulate(scenario, controller_name, out_dir, batch, plant, vehicle, wind, gain_mode,
             all_signals):
    """Simulate SCENARIO (a TOML file or a built-in name) and write results, metrics and a figure."""
    from rich.console import Console

    from quadsmc.controllers.compiled import CompiledFormError, compiled_form
    from quadsmc.integrity import OutputFolder, check_interrupt
    from quadsmc.limits import ResourceLimitError, check_simulation
    from quadsmc.scenario.files import load_scenario
    from quadsmc.simulation.loop import build_controller
    from quadsmc.simulation.loop import simulate as run

    rotorpy = plant == "rotorpy"
    if not rotorpy and (vehicle or wind):
        raise UsageFailure("--vehicle and --wind: expected --plant rotorpy")
    with user_input():
        sc = load_scenario(scenario)
        if gain_mode:
            from quadsmc.scenario.files import scenario_from_dict
            data = sc.to_dict()
            data["include"] = []
            data["controller"]["gains"] = gain_mode
            sc = scenario_from_dict(data, source=f"{scenario} with --gains {gain_mode}")
        if controller_name:
            sc = sc.with_controller(controller_name)  # the gains rule: nothing dropped silently
        vehicle = vehicle or sc.rotorpy.vehicle
        wind = wind if wind is not None else sc.rotorpy.wind
        if rotorpy:
            from quadsmc.plants.rotorpy import RotorPy
            from quadsmc.scenario.wind import make_wind
            try:
                make_wind(wind, sc.simulation.dt)
                sc = RotorPy(vehicle, wind).scenario(sc)
            except ImportError as exc:
                raise UsageFailure(str(exc)) from None
        # in simulate()'s order, so that a scenario with several mistakes is reported as
        # the Python API reports it
        check_simulation(sc.simulation.n_steps, batch)
        params = sc.true_params(batch)
        ctrl = build_controller(sc)
        compiled_form(ctrl, batch)  # a law's compiled contract, checked before the run
    out_dir = out_dir or (Path("runs") / sc.name / (f"rotorpy-{vehicle}" if rotorpy else "")
                          / ctrl.name.replace("+", "_").replace(":", "_"))
    folder = OutputFolder(out_dir)
    with user_input():
        stage = folder.open()
    _warnings_to_stderr()
    with folder, _progress() as bar:
        task = bar.add_task(_fit(f"{sc.name} / {ctrl.name}"), total=sc.simulation.n_steps)

        def report(k, n):
            check_interrupt()  # also RotorPy's own loop (every simulated second)
            bar.update(task, completed=k)

        with user_input(only=ResourceLimitError):  # the signals' logs, sized at the first step
            try:
                res = run(sc, ctrl, batch=batch, params=params, progress=report,
                          log_signals=True if all_signals else None,
                          plant=vehicle if rotorpy else "quadsmc")
            except CompiledFormError as exc:  # raised as its kernels compile, before a step
                raise UsageFailure(str(exc)) from None
        res.save(stage / "results.nc")
        table = res.metrics()
        from quadsmc.report.figures import plot_run
        from quadsmc.integrity import atomic_write

        atomic_write(stage / "metrics.csv", lambda p: table.to_csv(p, index=False))
        plot_run(res, stage / "run", member=0)
    console = Console()
    console.print(f"[bold]{sc.name}[/] / {ctrl.name}: {res.message}")
    _print_summary(console, table)
    console.print(f"wrote {out_dir}/results.nc, metrics.csv, run.png, run.json (run {folder.run})")
    if not res.success:
        sys.exit(1)


def _fit(text: str, width: int = 30) -> str:
    """``text`` cut to ``width`` characters with an ellipsis (progress bar names)."""
    return text if len(text) <= width else text[:width - 1] + "…"


def _print_summary(console, table):
    from rich.table import Table

    from quadsmc.table_files import text_value

    keep = table[table["metric"].isin(["rmse", "sse", "rise_time", "settling_time", "overshoot"])]
    if "member" in keep:
        keep = keep.groupby(["channel", "metric"], as_index=False)["value"].mean()
    pivot = keep.pivot_table(index="channel", columns="metric", values="value", sort=False,
                             dropna=False)
    t = Table(title="metrics against the reference as written (SPEC §11; m, rad; "
                    "rise/settling in s, overshoot in %)")
    t.add_column("channel")
    for c in pivot.columns:
        t.add_column(c, justify="right")
    for ch, row in pivot.iterrows():
        t.add_row(ch, *(text_value(v, ".4g") for v in row.values))
    console.print(t)


@cli.command(short_help="List the registered controllers, one line each.")
def controllers():
    """List the registered controllers, one line each."""
    from quadsmc.controllers import registered

    for name, kind, summary in registered():
        click.echo(f"{name:<12} {kind:<9} {summary}")
    click.echo("Pair a position and an attitude controller as POSITION+ATTITUDE, "
               "e.g. pid-pos+pid-att; user classes as module:Class.")


@cli.command(short_help="List the built-in scenarios.")
def scenarios():
    """List the built-in scenarios."""
    from quadsmc.scenario.files import builtin_scenarios, load_scenario

    for name in builtin_scenarios():
        first = (load_scenario(name).description.strip().splitlines() or [""])[0]
        click.echo(f"{name:<18} {first}")


@cli.command(short_help="Tune a controller's gains on a scenario (fair procedure).")
@click.argument("scenario")
@click.option("--controller", "controller_name", required=True,
              help="Controller to tune: an attitude, position or vehicle name (see docs/tuning.md).")
@click.option("--budget", type=click.IntRange(min=1), default=96, show_default=True,
              help="Closed-loop simulations (population x generations).")
@click.option("--seed", type=click.IntRange(min=0), default=0, show_default=True)
@click.option("--out", "out_file", type=click.Path(dir_okay=False, path_type=Path), default=None,
              help="Gains file to write (default runs/tune/CONTROLLER.toml).")
def tune(scenario, controller_name, budget, seed, out_file):
    """Tune a controller's gains on SCENARIO with the fair procedure of quadsmc.studies.tuning."""
    from quadsmc.scenario.files import load_scenario
    from quadsmc.studies.tuning import tune as run_tune
    from quadsmc.studies.tuning import tuning_problem, write_gains

    from quadsmc.integrity import check_writable

    out_file = out_file or Path("gains") / f"{controller_name}.toml"
    with user_input():
        sc = load_scenario(scenario)
        tuning_problem(controller_name)
        out_file = out_file or Path("runs") / "tune" / f"{controller_name}.toml"
        check_writable(out_file.parent)  # before the tuning runs, not after
    command = (f"quadsmc tune {scenario} --controller {controller_name} --budget {budget} "
               f"--seed {seed} --out {out_file}")
    with _progress() as bar:
        task = bar.add_task(_fit(f"{sc.name} / {controller_name}"), total=budget)
        res = run_tune(sc, controller_name, budget=budget, seed=seed,
                       progress=lambda k, n, best: bar.update(task, completed=k))
    write_gains(res, out_file, command)
    click.echo(f"{controller_name}: cost {res.start_cost:.4g} (defaults) -> {res.cost:.4g} "
               f"in {res.evaluations} runs, {res.wall_time:.0f} s; wrote {out_file}")


@cli.command(short_help="Train a learned residual over a controller by CMA-ES.")
@click.option("--base", default="pid", show_default=True,
              help="The controller the residual is added to (a compiled vehicle controller).")
@click.option("--tasks", default=None, help="Comma-separated training tasks (default: the "
              "benchmark tuning's training tasks).")
@click.option("--seeds", type=click.IntRange(min=1), default=3, show_default=True,
              help="Training runs per task (runs 1000 on: never a benchmark run).")
@click.option("--hidden", type=click.IntRange(min=1), default=8, show_default=True,
              help="Hidden units of the network.")
@click.option("--residual-scale", type=click.FloatRange(min=0, min_open=True), default=0.1,
              show_default=True, help="Largest residual, as a fraction of the input scales.")
@click.option("--sigma", type=click.FloatRange(min=0, min_open=True), default=0.1,
              show_default=True, help="CMA-ES initial step size.")
@click.option("--generations", type=click.IntRange(min=1), default=100, show_default=True)
@click.option("--popsize", type=click.IntRange(min=2), default=None,
              help="CMA-ES population (default: cma's, 4 + 3 ln n).")
@click.option("--minutes", type=click.FloatRange(min=0, min_open=True), default=None,
              help="Stop after this wall time (after the generation in flight).")
@click.option("--seed", type=click.IntRange(min=0), default=0, show_default=True)
@click.option("--out", "out_file", type=click.Path(dir_okay=False, path_type=Path),
              default=None, help="Policy file to write (default runs/train/learned-BASE.npz).")
def train(base, tasks, seeds, hidden, residual_scale, sigma, generations, popsize, minutes, seed,
          out_file):
    """Train a small MLP residual over --base on the benchmark's training split by CMA-ES.

    Fly the written file with [controller] name = "learned-pid" and
    [controller.gains] policy = "FILE" (docs/envs.md).
    """
    from quadsmc.integrity import check_writable
    from quadsmc.studies.benchmark import TASKS
    from quadsmc.studies.benchmark_tuning import TRAIN_SEED, TRAIN_TASKS, training_runs
    from quadsmc.studies.training import train as run_train

    task_list = _names(tasks, TRAIN_TASKS)
    unknown = [t for t in task_list if t not in TASKS]
    if unknown:
        raise UsageFailure(f"--tasks {unknown[0]!r}: unknown task; expected some of {', '.join(TASKS)}")
    out_file = out_file or Path("runs") / "train" / f"learned-{base}.npz"
    with user_input():
        from quadsmc.simulation.loop import build_controller
        from quadsmc.studies.benchmark import load_task
        from quadsmc.controllers.compiled import compiled_form

        if compiled_form(build_controller(load_task(task_list[0], "quadsmc", quick=True), base),
                         1) is None:
            raise ValueError(f"--base {base!r}: it has no compiled form; expected a compiled "
                             "vehicle controller (the residual runs inside its kernel)")
        out_file.parent.mkdir(parents=True, exist_ok=True)
        check_writable(out_file.parent)
    command = (f"quadsmc train --base {base} --tasks {','.join(task_list)} --seeds {seeds} "
               f"--hidden {hidden} --residual-scale {residual_scale:g} --sigma {sigma:g} "
               f"--generations {generations}" + (f" --popsize {popsize}" if popsize else "")
               + (f" --minutes {minutes:g}" if minutes else "") + f" --seed {seed}")
    from rich.progress import TextColumn

    with _progress(None, TextColumn("{task.completed:.0f}/{task.total:.0f} · best "
                                    "{task.fields[best]}")) as bar:
        task = bar.add_task(_fit(f"train learned-{base}"), total=generations, best="-")
        with user_input():
            res = run_train(base, tasks=task_list, seeds=seeds, hidden=hidden,
                            residual_scale=residual_scale, sigma=sigma, generations=generations,
                            popsize=popsize, seed=seed,
                            budget_s=None if minutes is None else 60.0 * minutes,
                            progress=lambda g, n, best: bar.update(task, completed=g,
                                                                   best=f"{best:.4g}"))
    res.policy.save(out_file, command=command, seed=seed, base=base, tasks=list(task_list),
                    seeds=seeds, campaign_seed=TRAIN_SEED,
                    runs=[r for _, r in training_runs(seeds)], cost=res.cost,
                    base_cost=res.base_cost, generations=res.generations,
                    evaluations=res.evaluations, wall_time_s=round(res.wall_time, 1))
    click.echo(f"learned-{base}: training cost {res.base_cost:.4g} ({base}) -> {res.cost:.4g} "
               f"in {res.generations} generations, {res.wall_time:.0f} s; wrote {out_file}")


@cli.command(short_help="Reproduce the paper's study: figures, metrics, claims, report.")
@click.option("--out", "out_dir", type=click.Path(file_okay=False, path_type=Path),
              default=Path("paper-out"), show_default=True, help="Output folder.")
@click.option("--quick", is_flag=True, help="4 s runs instead of the paper's 20 s (for CI).")
@click.option("--gains", type=click.Choice(["paper", "tuned", "learning"]), default="paper",
              show_default=True,
              help="paper: the controllers' defaults (the paper's gains for NN-FISMC and "
                   "NN-BFTSMC); tuned: every controller's quadsmc/gains/<name>.toml; learning: "
                   "paper, with NN-FISMC's adaptation rates of quadsmc/gains/learning.")
@click.option("--workers", type=click.IntRange(min=1), default=2, show_default=True,
              help="Processes running the pairings in parallel.")
@click.option("--ablation", is_flag=True,
              help="Also fly each NN controller published / networks frozen / nominal "
                   "feed-forward / oracle truth: ablation.md, ablation.csv (docs/estimation.md).")
@click.option("--rotors/--no-rotors", default=True, show_default=True,
              help="Also re-run the comparisons on real actuators (paper-rotors, auto and "
                   "benchmark-tuned gains; "
                   "docs/actuators.md), appended to claims.md and the report.")
@click.option("--theory", is_flag=True,
              help="Also check Theorems 2 and 3 against the proposed pair's runs: Fig. 8, "
                   "theory.md, theory.csv (docs/theory.md).")
@click.option("--duration", type=click.FloatRange(min=0, min_open=True), default=None,
              help="Run length in s, over --quick (a quick look; the paper's is 20 s).")
@click.option("--figures", "figure_names", default=None, metavar="NAMES",
              help="Comma-separated figures to draw (fig2 ... fig7, trajectory3d); default all.")
def paper(out_dir, quick, gains, workers, ablation, rotors, theory, duration, figure_names):
    """Reproduce the paper's simulation study (SPEC §10): Figs. 2-6, metrics, claims, report."""
    import time

    from rich.console import Console
    from rich.table import Table

    from quadsmc.studies.paper import run_study
    from quadsmc.studies.paper_setup import gain_sources
    from quadsmc.studies.paper_setup import unavailable_pairings
    from quadsmc.report.claims import PAIRINGS
    from quadsmc.report.claims import summary_rows

    from quadsmc.integrity import check_writable

    from quadsmc.report.paper_figures import FIGURES

    t0 = time.perf_counter()
    figures = _names(figure_names, FIGURES)
    with user_input():
        unknown = [f for f in figures if f not in FIGURES]
        if unknown or not figures:
            raise ValueError(f"--figures {figure_names!r}: expected names among "
                             f"{', '.join(FIGURES)}")
        check_writable(out_dir)
        unavailable = unavailable_pairings()
        gain_sources(gains, [p for p in PAIRINGS if p not in unavailable])
    with _progress() as bar:
        tasks, finished = {}, set()

        def progress(task, done, total):
            if task not in tasks:
                tasks[task] = bar.add_task(_fit(task), total=total)
            elif bar.disable and done >= total > 0 and task not in finished:
                finished.add(task)  # no live display: one line per finished task
                click.echo(f"{task}: done ({time.perf_counter() - t0:.1f} s)", err=True)
            bar.update(tasks[task], completed=done, total=total)

        study = run_study(out_dir, quick=quick, duration=duration, gains=gains, workers=workers,
                          progress=progress, rotors=rotors, ablation=ablation, theory=theory,
                          figures=figures)
    console = Console()
    for p, why in study.unavailable.items():
        console.print(f"[yellow]{p}: {why}[/]")
    t = Table(title=f"claims (SPEC §10), gains: {gains}")
    for c in ("claim", *study.variants, "summary"):
        t.add_column(c)
    for row in summary_rows(study.claims, study.variants):
        t.add_row(*row)
    console.print(t)
    if study.rotors is not None:
        t = Table(title="claims on real actuators (paper-rotors: auto gains; "
                        "paper-rotors-tuned: benchmark-tuned gains)")
        for c in ("claim", *study.rotors.variants, "summary"):
            t.add_column(c)
        for row in summary_rows(study.rotors.claims, study.rotors.variants):
            t.add_row(*row)
        console.print(t)
    console.print(f"wrote {out_dir}/claims.md, report.html, metrics.csv and per variant "
                  f"fig2-fig7, trajectory3d, metrics.csv, metrics.md, <pairing>.nc "
                  f"in {time.perf_counter() - t0:.1f} s")
    if study.ablation is not None:
        t = Table(title="claim: the neural estimator improves tracking")
        for c in ("law", "scenario", "verdict", "reason"):
            t.add_column(c)
        for c in study.ablation.claims:
            t.add_row(c.claim.split("(")[-1].rstrip(")"), c.variant, c.verdict, c.reason)
        console.print(t)
        console.print(f"wrote {out_dir}/ablation.md, ablation.csv")
    for c in study.theory:
        console.print(f"finite-time convergence, {c.variant}: {c.verdict}")
    if theory:
        console.print(f"wrote {out_dir}/theory.md, theory.csv and per variant fig8")


@cli.command(short_help="Check the paper's Theorems 2 and 3 on a results file.")
@click.argument("results", type=click.Path(exists=True, dir_okay=False, path_type=Path))
@click.option("--out", "out_dir", type=click.Path(file_okay=False, path_type=Path), default=None,
              help="Output folder (default: the results file's folder).")
@click.option("--oracle", is_flag=True,
              help="Also fly the scenario with exact estimates (the ablation's oracles).")
def theory(results, out_dir, oracle):
    """Check Theorems 2 and 3 on RESULTS (an nn-bftsmc+nn-fismc results file): fig8, theory.md."""
    from quadsmc.studies.theory import write_run_theory

    out_dir = out_dir or results.parent
    with user_input(f"{results}: "):
        try:
            files, claims = write_run_theory(results, out_dir, oracle=oracle)
        except OSError as exc:
            raise ValueError(f"cannot read ({exc}); expected a quadsmc results file") from None
    for c in claims:
        click.echo(f"finite-time convergence, {c.variant}: {c.verdict}")
    click.echo("wrote " + ", ".join(str(f) for f in files))


@cli.command(short_help="Run a Monte Carlo robustness campaign on Dask.")
@click.argument("scenario")
@click.option("--controller", "controller_names", default=None,
              help="Controller name(s), comma-separated (NAME[,NAME...]); default: the scenario's.")
@click.option("--runs", type=int, default=None,
              help="Number of Monte Carlo runs; default montecarlo.runs of the scenario.")
@click.option("--seed", type=int, default=None,
              help="Campaign seed; default montecarlo.seed, else simulation.seed.")
@click.option("--out", "out_dir", type=click.Path(file_okay=False, path_type=Path), required=True,
              help="Campaign folder (runs.csv, summary.csv, draws.csv, plots/, chunks/, manifest.json).")
@click.option("--scheduler", default=None,
              help="Address of a running Dask scheduler (tcp://host:port); default an embedded "
                   "LocalCluster.")
@click.option("--workers", type=int, default=None,
              help="Worker processes of the embedded cluster (1 thread each); default one per CPU.")
@click.option("--chunk", type=int, default=None,
              help="Runs per task, simulated as one batch; default montecarlo.chunk, else 250.")
@click.option("--resume", is_flag=True,
              help="Continue the campaign in --out, skipping its finished chunks.")
def montecarlo(scenario, controller_names, runs, seed, out_dir, scheduler, workers, chunk, resume):
    """Run a Monte Carlo robustness campaign of SCENARIO on Dask (see docs/montecarlo.md)."""
    from rich import box
    from rich.console import Console
    from rich.table import Table

    from quadsmc.studies.campaign import plan_campaign
    from quadsmc.studies.campaign_errors import CampaignError, CampaignInterrupted
    from quadsmc.scenario.files import load_scenario

    with user_input():
        sc = load_scenario(scenario)
        names = [n.strip() for n in (controller_names or sc.controller.name).split(",")]
        flown = [sc.with_controller(n) for n in names]  # the gains rule, before any run
        if len(names) == 1:
            sc = flown[0]
        plan = plan_campaign(sc, names, runs=runs, out=out_dir, seed=seed, chunk=chunk,
                             scheduler=scheduler, workers=workers, resume=resume)
    bar = _campaign_progress()
    if not bar.disable:
        click.echo(f"{sc.name}: {plan.runs} runs of {', '.join(names)}", err=True)
    with bar:
        task = bar.add_task("runs", total=None, failures=0)
        try:
            res = plan.run(progress=lambda done, total, failures: bar.update(
                task, completed=done, total=total, failures=failures))
        except CampaignInterrupted as exc:  # lost scheduler or workers: resumable
            raise RunFailure(str(exc)) from None
        except CampaignError as exc:  # no dask.distributed, or the scheduler is unreachable
            raise UsageFailure(str(exc)) from None
    console = Console()
    m = res.manifest
    console.print(f"[bold]{sc.name}[/]: {res.message}; seed {m['seed']}, chunk {m['chunk']}, "
                  f"{m['wall_time_s']:.1f} s on {m['scheduler'] or 'no cluster (all resumed)'}")
    from quadsmc.table_files import text_value

    s = res.summary
    s = s[(s["channel"] + "." + s["metric"]).isin(m["headline"])]
    console.print("headline metrics over the runs (summary.csv has them all):")
    for ctrl in dict.fromkeys(s["controller"]):
        rows = s[s["controller"] == ctrl]
        fail = rows["failure_rate"].iloc[0] if len(rows) else float("nan")
        t = Table(title=f"{ctrl}: {text_value(100 * fail, '.3g')} % diverged",
                  box=box.SIMPLE_HEAD, title_justify="left")
        for c in ("metric", "mean", "p50", "p95", "cvar95"):
            t.add_column(c, justify="left" if c == "metric" else "right", no_wrap=True)
        for _, r in rows.iterrows():
            t.add_row(f"{r['channel']}.{r['metric']}",
                      *(text_value(r[c], ".4g") for c in ("mean", "p50", "p95", "cvar95")))
        console.print(t)
    console.print(f"wrote {out_dir}/runs, summary, draws (.csv and .parquet), plots/, "
                  "manifest.json")


@cli.command(short_help="Check an output folder's files against their recorded SHA-256.")
@click.argument("folder", type=click.Path(path_type=Path))
def verify(folder):
    """Check every file of an output FOLDER (run.json) or campaign (manifest.json) against its
    recorded SHA-256; exit 2 and name each file that differs."""
    from quadsmc.integrity import verify_folder

    with user_input():
        checked, problems = verify_folder(folder)
    for line in problems:
        click.echo(f"{folder}: {line}", err=True)
    if problems:
        raise UsageFailure(f"{folder}: {len(problems)} of {checked} files fail their checksum")
    click.echo(f"{folder}: {checked} files match their recorded SHA-256")


@cli.command(short_help="Write the tables of every controller on real actuators.")
@click.option("--out", "out_dir", type=click.Path(file_okay=False, path_type=Path),
              default=Path("actuators-out"), show_default=True,
              help="Output folder; its actuators.md gets one section per table made, the "
                   "other sections kept.")
@click.option("--part", type=click.Choice(["all", "acceptance", "diagnosis", "crazyflie",
                                           "adrc", "l1", "pair"]),
              default="all", show_default=True,
              help="Which table to make (crazyflie, adrc, l1, pair: the diagnosis of the "
                   "crazyflie's, ADRC's, L1-se3's and the paper pair's crazyflie step failures).")
@click.option("--plant", "plants", multiple=True,
              type=click.Choice(["quadsmc", "hummingbird", "crazyflie"]),
              help="Plants of the acceptance table (repeatable; default all three).")
@click.option("--duration", type=click.FloatRange(min=0.1), default=None,
              help="Shorten every flight to this many seconds (a quick look; the figures "
                   "docs/actuators.md quotes are made without it).")
@click.option("--rotorpy-dt", "rotorpy_dt", type=click.FloatRange(min=1e-4), default=None,
              help="RotorPy's plant step, s (default the scenario's; the control step is kept "
                   "where it is a multiple).")
@click.option("--rotorpy-engine", "rotorpy_engine", type=click.Choice(["rotorpy", "compiled"]),
              default="rotorpy", show_default=True,
              help="Acceptance: how RotorPy's vehicles are stepped: rotorpy, RotorPy's own step "
                   "(an independent simulator, ~1.5 ms per step and member); compiled, its "
                   "port in numba (agrees to rounding, docs/rotorpy.md).")
@click.option("--controllers", "controllers", default=None,
              help="Comma-separated controllers of the acceptance table (names or "
                   "POSITION+ATTITUDE); default those of quadsmc.studies.actuators.CONTROLLERS.")
@click.option("--merge", is_flag=True,
              help="Acceptance: re-run only the named controllers and plants and merge their "
                   "rows into the table already in OUT (the other rows kept as printed, every "
                   "line judged again).")
def actuators(out_dir, part, plants, duration, rotorpy_dt, rotorpy_engine, controllers, merge):
    """Every controller on real actuators: the acceptance table and the diagnosis ablations,
    written into OUT/actuators.md (docs/actuators.md says what each table shows)."""
    from quadsmc.studies.actuator_diagnosis import (adrc_diagnosis, crazyflie_diagnosis,
                                                    crazyflie_markdown, diagnosis,
                                                    diagnosis_markdown, factor_markdown,
                                                    l1_diagnosis, pair_diagnosis, pair_markdown)
    from quadsmc.studies.actuators import (CONTROLLERS, PLANTS, acceptance, acceptance_markdown,
                                           check_controllers, merged_acceptance, write_doc)

    from quadsmc.integrity import check_writable

    plants = plants or PLANTS
    doc = out_dir / "actuators.md"
    with user_input():
        names = (CONTROLLERS if controllers is None
                 else check_controllers(controllers.split(",")))
        check_writable(out_dir)  # before the flights, not after
    if (merge or controllers is not None) and part != "acceptance":
        raise UsageFailure(f"--part {part}: --controllers and --merge are options of the "
                           "acceptance table; expected --part acceptance")
    cmd = "quadsmc actuators" + (f" --part {part}" if part != "all" else "") + "".join(
        f" --plant {p}" for p in plants if tuple(plants) != PLANTS) + (
        f" --duration {duration}" if duration else "") + (
        f" --rotorpy-dt {rotorpy_dt}" if rotorpy_dt else "") + (
        f" --rotorpy-engine {rotorpy_engine}" if rotorpy_engine != "rotorpy" else "") + (
        f" --controllers {','.join(names)}" if names != CONTROLLERS else "") + (
        " --merge" if merge else "")
    say = lambda c: click.echo(f"{c.plant} {c.scenario} {c.controller}: "  # noqa: E731
                               f"{'diverged at %.2f s' % c.diverged_at if c.diverged else 'flew'}, "
                               f"saturated {100 * c.saturated:.2f} %", err=True)
    if part in ("all", "diagnosis"):
        rows = diagnosis(duration=duration, progress=say)
        write_doc(doc, "diagnosis", diagnosis_markdown(rows, cmd))
    if part in ("all", "crazyflie"):
        rise, pid = crazyflie_diagnosis(progress=say)
        write_doc(doc, "diagnosis-crazyflie", crazyflie_markdown(rise, pid, cmd))
    if part in ("all", "adrc"):
        ours, crazyflie = adrc_diagnosis(progress=say)
        write_doc(doc, "diagnosis-adrc", factor_markdown(
            ours, cmd, "`adrc-pos+adrc` (`auto` gains, anti-windup on) on our plant (rotors, "
            "20 ms lag).") + "\n\n" + factor_markdown(
            crazyflie, cmd, "`adrc-pos+adrc` on RotorPy's crazyflie, then on our plant with "
            "its parameters, limits and 72 ms lag."))
    if part in ("all", "l1"):
        hummingbird, crazyflie = l1_diagnosis(progress=say)
        write_doc(doc, "diagnosis-l1", "\n\n".join(factor_markdown(
            rows, cmd, f"`l1-se3` (`auto` gains, anti-windup on) with se3's earlier feedforward "
            f"(`feedback`) on RotorPy's {v}, then on our plant with its parameters, limits "
            "and lag.") for v, rows in (("hummingbird", hummingbird), ("crazyflie", crazyflie))))
    if part in ("all", "pair"):
        write_doc(doc, "diagnosis-pair", pair_markdown(pair_diagnosis(progress=say), cmd))
    if part in ("all", "acceptance"):
        with user_input():
            if merge:  # refuse a missing table before the flights
                merged_acceptance(doc, [], cmd)
            cells = acceptance(controllers=names, plants=plants, duration=duration,
                               progress=say, rotorpy_dt=rotorpy_dt,
                               rotorpy_engine=rotorpy_engine)
            if merge:
                write_doc(doc, "acceptance", merged_acceptance(doc, cells, cmd))
            else:
                section = "acceptance" + "".join(f"-{'-'.join(v)}" for v, full in (
                    (plants, PLANTS), (names, CONTROLLERS)) if tuple(v) != full)
                write_doc(doc, section, acceptance_markdown(cells, cmd))
    click.echo(f"wrote {doc}")


def _names(text, default):
    return tuple(n.strip() for n in text.split(",") if n.strip()) if text else tuple(default)


@cli.command(short_help="Run the robust-control benchmark and write its leaderboard.")
@click.option("--quick", is_flag=True, help="1 seed, 5 s tasks, our plant only (unless given).")
@click.option("--tasks", "tasks", default=None,
              help="Comma-separated task names (quadsmc.studies.benchmark.TASKS) or scenario files; "
                   "default all.")
@click.option("--controllers", "controllers", default=None,
              help="Comma-separated controller names, POSITION+ATTITUDE pairings or "
                   "module:Class; default every registered vehicle controller, the paper's "
                   "pairings and INDI.")
@click.option("--plants", "plants", default=None,
              help="Comma-separated plants: quadsmc, hummingbird, crazyflie; default all "
                   "(quadsmc with --quick).")
@click.option("--seeds", type=int, default=None, help="Runs per cell; default 10 (1 with --quick).")
@click.option("--out", "out_dir", type=click.Path(file_okay=False, path_type=Path),
              default=Path("benchmark-out"), show_default=True,
              help="Output folder (leaderboard.csv/.md/.html, runs.csv, cells/).")
@click.option("--scheduler", default=None,
              help="Address of a running Dask scheduler; default an embedded LocalCluster.")
@click.option("--workers", type=int, default=None,
              help="Worker processes of the embedded cluster; default one per CPU.")
@click.option("--resume", is_flag=True, help="Continue the benchmark in --out.")
@click.option("--limits", "limits", default=None, is_flag=False, flag_value="all",
              help="Instead of the leaderboard: each controller's failure point per "
                   "disturbance kind (comma-separated kinds, or all) and delay margin, by "
                   "bisection: limits.csv, limits.md, limits.png.")
@click.option("--gains", type=click.Choice(["auto", "tuned", "benchmark-tuned"]), default="auto",
              show_default=True,
              help="auto: every controller on the vehicle-scaled rule; tuned: each on its "
                   "shipped quadsmc/gains file (same tuner and budget for all), over that rule; "
                   "benchmark-tuned: each on the gains --tune wrote (--tuned-gains).")
@click.option("--rotorpy-engine", "rotorpy_engine", type=click.Choice(["compiled", "rotorpy"]),
              default="compiled", show_default=True,
              help="How the RotorPy plants are stepped: compiled, RotorPy's Multirotor ported to "
                   "numba (agrees to rounding, docs/rotorpy.md); rotorpy, RotorPy's own step.")
@click.option("--tune", "tune", type=int, default=None, metavar="BUDGET",
              help="First tune every controller on every plant (BUDGET candidates each, at "
                   "least 12) on the training tasks and seeds, then fly auto and the tuned gains "
                   "side by side (docs/leaderboard.md).")
@click.option("--tune-tasks", "tune_tasks", default=None,
              help="With --tune: comma-separated training tasks; default all but the "
                   "held-out four (SPEC 15.1).")
@click.option("--held-out", "held_out", default=None,
              help="With --tune: comma-separated held-out tasks; default circle-fast, "
                   "lemniscate-6, motor-loss, noisy (every task not trained on).")
@click.option("--tune-seeds", "tune_seeds", type=int, default=None,
              help="With --tune: training runs per training task (default 3), drawn apart from "
                   "the evaluation seeds.")
@click.option("--tuned-gains", "tuned_gains", type=click.Path(file_okay=False, path_type=Path),
              default=None, help="Folder of the benchmark-tuned gains files, written by --tune "
                                 "and read by --gains benchmark-tuned (default OUT/gains; "
                                 "'shipped': those shipped with quadsmc, tuned by --tune 96).")
def benchmark(quick, tasks, controllers, plants, seeds, out_dir, scheduler, workers, resume,
              limits, gains, rotorpy_engine, tune, tune_tasks, held_out, tune_seeds, tuned_gains):
    """The robust-control benchmark: tasks x controllers x plants x seeds (docs/benchmark.md)."""
    from rich.console import Console
    from rich.table import Table

    from quadsmc.studies.benchmark import DEFAULT_CONTROLLERS, PLANTS, TASKS, run_benchmark
    from quadsmc.studies.campaign_errors import CampaignError, CampaignInterrupted

    seeds = seeds if seeds is not None else (1 if quick else 10)
    if tune is None and (tune_tasks or held_out or tune_seeds is not None):
        raise UsageFailure("--tune-tasks, --held-out and --tune-seeds: given without --tune; "
                           "expected --tune BUDGET")
    limit_plants = _names(plants, ("quadsmc",))  # --limits: our plant unless named (RotorPy: slow)
    plants = _names(plants, ("quadsmc",) if quick else PLANTS)
    done = set()
    if limits:
        from quadsmc.studies.margins import KINDS, limits_study

        if gains != "auto" or tune is not None:
            raise UsageFailure(f"--{'tune' if tune is not None else 'gains ' + gains} with "
                               "--limits: the limits use auto gains only; expected neither")

        with user_input():
            try:
                limits_study(out_dir, _names(controllers, DEFAULT_CONTROLLERS),
                                     tuple(KINDS) if limits == "all" else _names(limits, ()),
                                     seeds=seeds, quick=quick, scheduler=scheduler,
                                     workers=workers, plants=limit_plants,
                                     rotorpy_engine=rotorpy_engine)
            except CampaignInterrupted as exc:
                raise RunFailure(str(exc)) from None
            except CampaignError as exc:
                raise UsageFailure(str(exc)) from None
        click.echo((Path(out_dir) / "limits.md").read_text())
        return

    def progress(cell, d, total):
        if d >= total and cell not in done:
            done.add(cell)
            click.echo(f"{cell}: {total} runs done", err=True)

    def tuned(o):
        click.echo(f"tuned {o.problem.controller} on {o.problem.plant}: cost {o.start_cost:.3f} "
                   f"(auto) -> {o.cost:.3f} in {o.evaluations} candidates, {o.wall_time:.0f} s",
                   err=True)

    given = click.get_current_context().params
    command = "quadsmc benchmark" + "".join(
        f" --{_OPTION.get(k, k).replace('_', '-')}" + ("" if v is True else f" {v}")
        for k, v in given.items() if v not in (None, False) and k != "limits"
        and not (k == "gains" and v == "auto") and not (k == "rotorpy_engine" and v == "compiled")
        and not (k == "out_dir")) + f" --out {out_dir}"
    with user_input():
        try:
            res = run_benchmark(out_dir, tasks=_names(tasks, TASKS), plants=plants,
                                controllers=_names(controllers, DEFAULT_CONTROLLERS),
                                seeds=seeds, quick=quick, scheduler=scheduler, workers=workers,
                                resume=resume, gains=gains, rotorpy_engine=rotorpy_engine,
                                progress=progress, tune=tune,
                                tune_tasks=_names(tune_tasks, ()) or None,
                                held_out=None if held_out is None else _names(held_out, ()),
                                tune_seeds=tune_seeds, tuned_gains=tuned_gains,
                                tune_progress=tuned, command=command)
        except CampaignInterrupted as exc:  # lost cluster, or a chunk killing its workers
            raise RunFailure(str(exc)) from None
        except CampaignError as exc:
            raise UsageFailure(str(exc)) from None
    console = Console()
    t = Table(title=f"score (relative position RMSE; {seeds} seed(s), "
                    f"{res.wall_time:.1f} s)")
    for c in ("plant", "controller", "relative RMSE", "95% CI", "tasks failed", "rank"):
        t.add_column(c)
    for r in res.score.itertuples():
        t.add_row(r.plant, r.controller, f"{r.relative_rmse:.3g}",
                  _ci(r.relative_rmse_low, r.relative_rmse_high), str(r.tasks_failed),
                  str(r.rank))
    console.print(t)
    if res.kendall is not None:
        for r in res.kendall.itertuples():
            console.print(f"{r.plant}, {r.split}: Kendall's tau between the auto and tuned "
                          f"rankings {r.tau:.2f} ({r.controllers} controllers)")
        console.print(f"wrote {out_dir}/gains/ and {out_dir}/benchmark-tuned/")
    console.print(f"wrote {out_dir}/leaderboard.csv, leaderboard.md, leaderboard.html, runs.csv")


_OPTION = {"out_dir": "out"}


def _ci(lo, hi) -> str:
    import math

    if not (isinstance(lo, float) and isinstance(hi, float)) or math.isnan(lo) or math.isnan(hi):
        return "—"
    return f"[{lo:.3g}, {'inf' if math.isinf(hi) else f'{hi:.3g}'}]"


def main(argv=None):
    """Entry point of the ``quadsmc`` script.

    Exit status: 0 done, 1 a simulation diverged, 2 a user's mistake, 3 the cluster was lost
    or a chunk kept killing its worker (resumable), 130 interrupted (Ctrl-C; no partial
    output is left).

    Ctrl-C never raises inside whatever code runs when it comes: the handler of
    :func:`quadsmc.integrity.catch_interrupts` notes it, the run stops at its next safe point
    (at most one simulated second away), and :func:`quadsmc.integrity.exit_interrupted`
    ends the process within :data:`quadsmc.integrity.GRACE_S` seconds when no safe point
    comes (an import, a compilation, a cluster starting).
    """
    import signal

    from quadsmc.integrity import catch_interrupts, interrupted

    if signal.getsignal(signal.SIGINT) is not signal.SIG_IGN:
        catch_interrupts()  # replaces the start-up handler
    rc = 0
    try:
        try:
            rc = cli.main(args=argv, prog_name="quadsmc", standalone_mode=False)
        except click.exceptions.Abort as exc:  # click turns Ctrl-C into Abort
            if isinstance(exc.__cause__ or exc.__context__, KeyboardInterrupt):
                raise KeyboardInterrupt from None
            click.echo("aborted", err=True)
            rc = 1
        except click.ClickException as exc:
            exc.show()
            rc = exc.exit_code
        except click.exceptions.Exit as exc:
            rc = exc.exit_code
        except SystemExit as exc:  # simulate's status 1
            rc = exc.code
    except KeyboardInterrupt:
        _interrupted(blank_written=True)
    if interrupted():  # seen after the last safe point: the run still ends as interrupted
        _interrupted()
    # the outputs are complete: a Ctrl-C during teardown changes nothing
    signal.signal(signal.SIGINT, signal.SIG_IGN)
    if isinstance(rc, int) and rc:  # --help or a missing command
        sys.exit(rc)


def _interrupted(blank_written=False):
    """Ctrl-C: say so, leave no partial output, exit 130 (:func:`~quadsmc.integrity.exit_interrupted`)."""
    import logging

    from quadsmc.integrity import exit_interrupted

    logging.disable(logging.CRITICAL)  # e.g. asyncio's "Task exception was never retrieved"
    exit_interrupted(130, blank_written=blank_written)


if __name__ == "__main__":  # pragma: no cover
    main()
