"""The `reachnav` command: one verb per stage, each a resumable step over cached artifacts."""

from __future__ import annotations

import functools
import os
import signal
import sys
from dataclasses import dataclass
from pathlib import Path

import click

os.environ.setdefault("PYOPENGL_PLATFORM", "egl")


@dataclass
class Session:
    """What every command shares: the resolved config, the workspace and the run options."""

    config: object
    workspace: Path
    workers: int
    quiet: bool
    scheduler: str | None = None

    @property
    def progress(self) -> bool:
        """Bars only on a terminal and when not quiet."""
        return not self.quiet and sys.stderr.isatty()


def _terminate(signum, frame):
    """SIGTERM acts like Ctrl-C: the current unit is dropped and nothing partial is marked done."""
    raise KeyboardInterrupt


def _fail(message: str, code: int = 2):
    """Print one clear error line and exit non-zero."""
    click.echo(f"reachnav: error: {message}", err=True)
    sys.exit(code)


DEFAULT_WORKERS = min(2, os.cpu_count() or 1)


def _global_options(top: bool) -> list:
    """The options every command takes, before its name (top) or after it (defaults unset)."""
    after = "" if top else " (also before the command)"
    return [
        click.option(
            "--config",
            "config_path",
            type=click.Path(dir_okay=False),
            default=None,
            help="YAML config (default: configs/default.yaml, the paper's parameters)." + after,
        ),
        click.option(
            "--set",
            "overrides",
            multiple=True,
            metavar="KEY=VALUE",
            help="Override one config value, e.g. --set train.epochs=3 (repeatable).",
        ),
        click.option(
            "--workspace",
            type=click.Path(file_okay=False),
            default="workspace" if top else None,
            show_default=top,
            help="Where artifacts live." + after,
        ),
        click.option(
            "--workers",
            type=int,
            default=DEFAULT_WORKERS if top else None,
            show_default=top,
            help="Local worker processes." + after,
        ),
        click.option(
            "--tasks",
            "tasks_file",
            type=click.Path(dir_okay=False, exists=True),
            default=None,
            help="JSON task list [{building, start: [x, y, phi], goal: "
            "[x, y]}] instead of sampling (the same as --set tasks.file=FILE)." + after,
        ),
        click.option("--quiet", is_flag=True, help="No progress bars." + after),
    ]


GLOBAL_NAMES = ("config_path", "overrides", "workspace", "workers", "tasks_file", "quiet")


def _with_options(options: list):
    """Apply click option decorators in the order they are listed."""

    def apply(f):
        for option in reversed(options):
            f = option(f)
        return f

    return apply


@click.group(context_settings={"help_option_names": ["-h", "--help"]})
@_with_options(_global_options(top=True))
@click.version_option(package_name="reachnav", prog_name="reachnav")
@click.pass_context
def cli(ctx, **options):
    """reachnav: visual navigation supervision from Hamilton-Jacobi reachability.

    Stages, each resumable and cached by a content hash of its config:
    compute-values -> generate -> train -> evaluate (or `run` for all four).
    The options below may also follow the command's name.
    """
    signal.signal(signal.SIGTERM, _terminate)
    ctx.obj = options


def session_command(f):
    """A command that takes the global options after its name too and gets the Session."""

    @functools.wraps(f)
    def command(*args, **kwargs):
        given = {k: kwargs.pop(k) for k in GLOBAL_NAMES}
        return f(_session(click.get_current_context().obj, given), *args, **kwargs)

    return _with_options(_global_options(top=False))(command)


def _session(before: dict, after: dict, retarget=None) -> Session:
    """The Session from the options before the command, overridden by those after it;
    `retarget(config)` gives a command's own settings (with them, --tasks names held-out tasks)."""
    from pipelines.config import ConfigError, load_config

    merged = {k: before[k] if after[k] is None else after[k] for k in GLOBAL_NAMES}
    overrides = tuple(before["overrides"]) + tuple(after["overrides"])
    try:
        config = load_config(merged["config_path"], list(overrides))
        extra = tuple(retarget(config)) if retarget else ()
        tasks_file = merged["tasks_file"]
        if tasks_file:
            field = "tasks.test_file" if extra else "tasks.file"
            extra += (f"{field}={Path(tasks_file).resolve()}",)
        if extra:
            config = load_config(merged["config_path"], list(overrides + extra))
    except ConfigError as err:
        _fail(str(err))
    return Session(
        config,
        Path(merged["workspace"]),
        max(1, merged["workers"]),
        bool(before["quiet"] or after["quiet"]),
    )


def _stage(name: str, session: Session, force: bool, scheduler: str | None = None, **options):
    """Run one stage with the shared error handling."""
    from importlib import import_module

    from pipelines.errors import ReachnavError

    session.scheduler = scheduler
    module = import_module(f"pipelines.stages.{name.replace('-', '_')}")
    try:
        for line in module.run(session, force=force, **options):
            click.echo(line)
    except KeyboardInterrupt:
        click.echo(
            f"reachnav: error: {name} interrupted; finished units are kept, run the same command "
            "to resume",
            err=True,
        )
        sys.stdout.flush()
        sys.stderr.flush()
        # the unit's cleanup has run; skip the interpreter's teardown, which a zarr I/O or numba
        # thread still busy from the dropped unit can crash (exit -11 instead of 130 under load)
        os._exit(130)
    except ReachnavError as err:  # the user's input or workspace; anything else is a bug
        _fail(str(err))
    except OSError as err:
        _fail(os_error(name, err))


def os_error(what: str, err: OSError) -> str:
    """What the system refused, and on which path: 'train: No space left on device: /ws/...'."""
    reason = err.strerror or str(err)
    paths = [p for p in (err.filename, err.filename2) if p is not None]
    return f"{what}: {reason}" + "".join(f": {p}" for p in paths)


FORCE = click.option("--force", is_flag=True, help="Recompute even if the artifact is done.")
SCHEDULER = click.option(
    "--scheduler",
    default=None,
    metavar="ADDRESS",
    help="Submit units to a Dask cluster (e.g. tcp://host:8786).",
)


@cli.command("compute-values")
@FORCE
@SCHEDULER
@session_command
def compute_values(session, force, scheduler):
    """Solve the TTC map of each building and a TTR map per navigation task."""
    _stage("compute-values", session, force, scheduler)


@cli.command()
@FORCE
@SCHEDULER
@session_command
def generate(session, force, scheduler):
    """Roll the MPC experts out into sharded zarr datasets of camera images and waypoints."""
    _stage("generate", session, force, scheduler)


@cli.command()
@FORCE
@session_command
def train(session, force):
    """Train the WayPtNav and end-to-end networks on the generated datasets."""
    _stage("train", session, force)


@cli.command()
@FORCE
@SCHEDULER
@session_command
def dagger(session, force, scheduler):
    """DAgger rounds (dagger.rounds): the network drives, the expert labels its states, retrain."""
    _stage("dagger", session, force, scheduler)


@cli.command()
@FORCE
@SCHEDULER
@session_command
def calibrate(session, force, scheduler):
    """Measure calibrate.arm's errors in closed loop; solve the calibrated value maps from them.

    Each replicate of the arm's network drives calibrate.tasks training tasks (taken in turn from
    each training building); at every replan its expert plans from the same state. The bound of
    the reachability-calibrated expert's value maps is the calibrate.quantile of the velocity gaps
    (|xy| m/s, |w| rad/s).
    """
    _stage("calibrate", session, force, scheduler)


@cli.command()
@FORCE
@SCHEDULER
@click.option("--replot", is_flag=True, help="Redraw plots and report from metrics.json only.")
@click.option(
    "--model",
    "models",
    multiple=True,
    metavar="[NAME=]PATH|AGENT",
    help="Drive this policy instead of the config's networks: a model.pt from train, its "
    "TorchScript export, or a configured network agent such as wayptnav-reachability "
    "(repeatable; the config's experts stay).",
)
@click.option(
    "--building",
    "buildings",
    multiple=True,
    metavar="ENTRY",
    help="Evaluate in this building instead of buildings.test: a ROS map YAML, a mesh file or "
    "an entry like '{procedural: {seed: 7}}' (repeatable). With --model or --building, "
    "--tasks FILE holds the held-out tasks; without it tasks.test_per_building are sampled.",
)
@_with_options(_global_options(top=False))
def evaluate(force, scheduler, replot, models, buildings, **given):
    """Closed-loop navigation of every agent in the held-out buildings: table, plots, report.

    Training artifacts are keyed by the training buildings only: a new held-out building or
    policy redoes only the held-out value maps and the evaluation.
    """
    from pipelines.stages.retarget import overrides

    def retarget(config):
        return overrides(config, models, buildings)

    session = _session(click.get_current_context().obj, given, retarget)
    _stage("evaluate", session, force, scheduler, replot=replot)


@cli.command()
@FORCE
@SCHEDULER
@session_command
def run(session, force, scheduler):
    """All stages in order (dagger only with dagger.rounds > 0; calibrate, then generate and
    train again for the calibrated expert, only when one is configured); finished ones are
    skipped. Ends with each stage's time.
    """
    import time

    from pipelines.stages.plan import calibrated

    times = {}
    networks = ["generate", "train"] + (["dagger"] if session.config.dagger.rounds else [])
    order = ["compute-values", *networks]
    if calibrated(session.config):
        order += ["calibrate", *networks]
    for name in [*order, "evaluate"]:
        opts = {"scheduler": scheduler} if name != "train" else {}
        start = time.perf_counter()
        _stage(name, session, force and name not in times, **opts)
        times[name] = times.get(name, 0.0) + time.perf_counter() - start
    click.echo(
        "wall time: "
        + ", ".join(f"{k} {v / 60:.1f} min" for k, v in times.items())
        + f"; total {sum(times.values()) / 60:.1f} min"
    )


@cli.command()
@session_command
def status(session):
    """Each stage's artifact key and whether it is done, partial, stale or missing."""
    from pipelines.errors import ReachnavError
    from pipelines.stages.common import plan_for
    from pipelines.store import Store

    store = Store(session.workspace)
    try:
        rows = plan_for(session).rows()
    except ReachnavError as err:
        _fail(str(err))
    width = max([28] + [len(variant) for _, variant, _ in rows])
    for stage, variant, art in rows:
        click.echo(f"{stage:15s} {variant:{width}s} {art.key}  {store.state(art)}")


@cli.command()
@click.option(
    "--out",
    type=click.Path(file_okay=False),
    default=None,
    help="Folder for the pictures (default: <workspace>/buildings).",
)
@click.option("--views", type=int, default=4, show_default=True, help="Camera views per building.")
@session_command
def buildings(session, out, views):
    """Draw each configured building: its occupancy and a strip of camera views."""
    _stage("buildings", session, False, out=out, views=views)


@cli.command()
@session_command
def verify(session):
    """Check every finished artifact against the digests in its manifest."""
    _stage("verify", session, False)


@cli.command()
@click.option(
    "--metrics",
    "metrics_path",
    type=click.Path(dir_okay=False, exists=True),
    default=None,
    help="A metrics.json to show (default: this config's evaluation).",
)
@session_command
def report(session, metrics_path):
    """Print the paper-versus-ours tables of a finished evaluation (read only)."""
    import json

    from pipelines.errors import ReachnavError
    from pipelines.evaluation.report import summary
    from pipelines.stages.common import plan_for, require
    from pipelines.store import METRICS

    try:
        if metrics_path is None:
            art = plan_for(session).evaluate
            require(art, "the evaluation", "reachnav evaluate")
            metrics_path = art.path / METRICS
        text = summary(json.loads(Path(metrics_path).read_text()))
    except ReachnavError as err:
        _fail(str(err))
    except (ValueError, KeyError) as err:
        _fail(f"{metrics_path}: not a reachnav metrics document ({err})")
    click.echo(text)


@cli.command()
@click.argument("model", type=click.Path(dir_okay=False, exists=True))
@click.argument("out", type=click.Path(dir_okay=False))
def export(model, out):
    """Write MODEL.pt (from train) as TorchScript OUT.pt: torch.jit.load runs it without reachnav.

    The module takes (image uint8 (B, H, W, 3), goal (B, 2), speed (B, 2) = [v, w]) and returns
    the waypoint (B, 3) [x, y, theta] in the robot frame, or the controls (B, K, 2).
    """
    from pipelines.api import export_torchscript
    from pipelines.errors import ReachnavError

    try:
        meta = export_torchscript(model, out)
    except ReachnavError as err:
        _fail(f"export: {err}")
    except OSError as err:
        _fail(os_error("export", err))
    click.echo(f"{out}: TorchScript, {meta['head']} head; outputs {meta['outputs']}")


if __name__ == "__main__":
    cli()
