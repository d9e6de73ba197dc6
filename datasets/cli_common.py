"""What every `orchard-*` command shares: options, one-line errors, summaries (the results folder: `results_folder`).

Commands stay thin: parse, call one library function, report. Heavy imports (Open3D, GTSAM,
KISS-ICP) happen inside the command bodies so that `--help` answers at once.
"""

from __future__ import annotations

import functools
import json
import os
import sys
import time
import traceback
import warnings
from pathlib import Path
from typing import Any, Callable, Optional

import typer

from datasets import __version__, results_folder
from datasets.atomic_write import written_atomically
from datasets.cli_start import running, started
from datasets.errors import OrchardError

# Reusable option declarations (typer reads them from the default values).
OutputOpt = typer.Option(None, "-o", "--output", help="Results folder (default results/<command>-<timestamp>/).")
JsonOpt = typer.Option(False, "--json", help="Print the summary as one JSON object.")
ConfigOpt = typer.Option(None, "--config", help="YAML file overriding the default settings.")


def _dump_needs_no_input(ctx: typer.Context, value: bool) -> bool:
    """With --dump-config the command's inputs are not asked for: it prints the settings before
    it reads any (`orchard-map --dump-config > map.yaml`, as `orchard-sim --dump-config`)."""
    if value:
        required = [param for param in ctx.command.params if param.required]
        for param in required:
            param.required = False
        ctx.call_on_close(lambda: [setattr(param, "required", True) for param in required])
    return value


DumpConfigOpt = typer.Option(False, "--dump-config", callback=_dump_needs_no_input, is_eager=True,
                             help="Print the settings in effect as YAML and exit.")


def _print_version(value: bool) -> None:
    if value:
        typer.echo(f"orchard-slam {__version__}")
        raise typer.Exit()


VersionOpt = typer.Option(False, "--version", callback=_print_version, is_eager=True, help="Print the version and exit.")


def make_app(help_text: str) -> typer.Typer:
    """A one-command typer app with tracebacks off (errors are reported by `guarded`)."""
    return typer.Typer(
        help=help_text,
        add_completion=False,
        pretty_exceptions_enable=False,
        context_settings={"help_option_names": ["-h", "--help"]},
    )


def run_and_exit(app: typer.Typer) -> None:
    """Run a command's app as its console script, then end the process without the interpreter's
    teardown: the results are written and closed by then, and the finalisers of numba's, GTSAM's
    and numpy's objects only delay the exit (0.2-0.4 s CPU after an odometry run). The exit status
    is the app's; an unexpected exception still ends the usual way (traceback)."""
    try:
        app()
        code = 0
    except SystemExit as exc:
        code = exc.code
    if isinstance(code, str):  # what sys.exit("message") would print
        sys.stderr.write(code + "\n")
        code = 1
    sys.stdout.flush()
    sys.stderr.flush()
    os._exit(code or 0)


def fail(command: str, message: str) -> None:
    """Print one line naming the problem and exit 1."""
    typer.echo(f"{command}: error: {message}", err=True)
    raise typer.Exit(1)


def report_recovered_bags(command: str) -> None:
    """One stderr line per bag that was read only by recovering it (a rebuilt index, a cut-off end),
    so that a result from part of a recording does not pass for the whole of it."""
    from datasets.ros1_recovery import RECOVERED

    for path, note in RECOVERED.items():
        typer.echo(f"{command}: note: {path}: {note}", err=True)
    RECOVERED.clear()


def _one_line_warnings(command: str) -> Callable:
    """A `warnings.showwarning` that prints a UserWarning as `command: warning: message` (not the
    file, line and source of the library call); other warnings, and all with ORCHARD_DEBUG=1, as usual."""
    default = warnings.showwarning

    def show(message, category, filename, lineno, file=None, line=None):
        if issubclass(category, UserWarning) and not os.environ.get("ORCHARD_DEBUG"):
            typer.echo(f"{command}: warning: {message}", err=True)
        else:
            default(message, category, filename, lineno, file, line)

    return show


def guarded(command: str, report_recovery: bool = True, started_by_progress: bool = False) -> Callable:
    """Decorator for a command body: known errors become one line on stderr and exit status 1, and
    a library's UserWarning one `warning:` line.

    Set ORCHARD_DEBUG=1 to see the traceback of an unexpected error. With `report_recovery`, bags
    read only by recovering them are named on stderr when the body returns. The start-up ends
    (`cli_start.started`: the garbage collector runs again) as the body begins, or with
    `started_by_progress` at its first progress report (`progress_bar`), once the body's own
    imports and set-up are done.
    """

    def wrap(fn: Callable) -> Callable:
        @functools.wraps(fn)
        def inner(*args, **kwargs):
            with warnings.catch_warnings():
                warnings.showwarning = _one_line_warnings(command)
                return _run(*args, **kwargs)

        def _run(*args, **kwargs):
            running()
            if not started_by_progress:
                started()
            global _SUMMARIES
            outer = results_folder.tracking()
            outer_summaries, _SUMMARIES = _SUMMARIES, _Summaries(command)
            started_s, succeeded = time.time(), False
            try:
                result = _body(*args, **kwargs)
                succeeded = True
                return result
            finally:
                started()
                summaries, _SUMMARIES = _SUMMARIES, outer_summaries
                if succeeded:
                    summaries.warn_replaced()
                results_folder.settle(command, outer, started_s if succeeded else None)

        def _body(*args, **kwargs):
            try:
                if report_recovery:
                    from datasets.ros1_recovery import RECOVERED

                    RECOVERED.clear()  # name only what this command read
                result = fn(*args, **kwargs)
                if report_recovery:
                    report_recovered_bags(command)
                return result
            except (typer.Exit, typer.Abort, SystemExit):
                raise
            except KeyboardInterrupt:
                typer.echo(f"{command}: interrupted", err=True)
                raise typer.Exit(130)
            except OrchardError as exc:
                fail(command, str(exc))
            except OSError as exc:
                name = f": {exc.filename}" if exc.filename else ""
                fail(command, f"{exc.strerror or exc}{name}")
            except MemoryError as exc:  # the input or its settings, not a bug: numpy names the array it wanted
                fail(command, f"out of memory{f': {exc}' if str(exc) else ''} (a grid resolution or an input too large "
                              "for this machine?)")
            except Exception as exc:  # a bug: still one line, the traceback on request
                if _raised_by_interrupt(exc):
                    typer.echo(f"{command}: interrupted", err=True)
                    raise typer.Exit(130) from None
                if os.environ.get("ORCHARD_DEBUG"):
                    traceback.print_exc()
                fail(command, f"internal error ({type(exc).__name__}: {exc}); rerun with ORCHARD_DEBUG=1 for details")

        return inner

    return wrap


def _raised_by_interrupt(exc: BaseException) -> bool:
    """Whether a KeyboardInterrupt caused `exc`: Ctrl-C inside a compiled function or an extension's
    import comes back wrapped (numba's 'SystemError: ... returned a result with an exception set',
    'ImportError: initialization failed' of gtsam)."""
    seen = set()
    while exc is not None and id(exc) not in seen:
        if isinstance(exc, KeyboardInterrupt):
            return True
        seen.add(id(exc))
        exc = exc.__cause__ or exc.__context__
    return False


class _Summaries:
    """The summaries a command writes and prints carry `"command": NAME` first (`to_json`), so that a
    folder several commands wrote into says whose summary.json it holds; one that replaced another
    command's is said after a run that succeeded, as `results_folder` says an -o folder's earlier
    files: 'orchard-map: warning: OUT/summary.json was orchard-odometry's; replaced'. One place for
    every command: the pipelines write their own summaries, through `to_json` and `write_text_whole`."""

    def __init__(self, command: str):
        self.command = command
        self.replaced: dict[Path, str] = {}  # path -> the command whose summary it held

    def replacing(self, path: Path) -> None:
        """Note whose summary.json `path` holds, before this command writes it."""
        earlier = _summary_command(path)
        if earlier is not None and earlier != self.command:
            self.replaced.setdefault(path, earlier)

    def warn_replaced(self) -> None:
        for path, earlier in self.replaced.items():
            typer.echo(f"{self.command}: warning: {path} was {earlier}'s; replaced", err=True)


def with_command(summary: dict, command: str) -> dict:
    """`summary` with `"command": command` as its first key."""
    return {"command": command, **{k: v for k, v in summary.items() if k != "command"}}


def _summary_command(path: Path) -> str | None:
    """The command named in the summary.json at `path`, None where there is none (an older summary,
    not JSON, no file)."""
    try:
        command = json.loads(path.read_text()).get("command")
    except (OSError, ValueError, AttributeError):
        return None
    return command if isinstance(command, str) else None


# The summaries of the guarded command running (None: a library caller, whose summaries name no command).
_SUMMARIES: _Summaries | None = None
SUMMARY_NAME = "summary.json"


def _jsonable(value: Any) -> Any:
    import numpy as np

    if isinstance(value, dict):
        return {str(k): _jsonable(v) for k, v in value.items()}
    if isinstance(value, (list, tuple)):
        return [_jsonable(v) for v in value]
    if isinstance(value, np.ndarray):
        return _jsonable(value.tolist())
    if isinstance(value, np.generic):
        return value.item()
    if isinstance(value, Path):
        return str(value)
    if isinstance(value, float) and not np.isfinite(value):
        return None
    return value


def to_json(summary: dict) -> str:
    """A summary as JSON; under a guarded command, with `"command": NAME` first."""
    if _SUMMARIES is not None and isinstance(summary, dict):
        summary = with_command(summary, _SUMMARIES.command)
    return json.dumps(_jsonable(summary), indent=2)


def write_text_whole(path: Path, text: str) -> None:
    """`text` into `path` whole or not at all (`written_atomically`): a full disk leaves the earlier
    file or none, never a cut summary.json that no JSON reader takes, and says 'cannot write PATH: CAUSE'.
    Under a command, whose summary.json it replaces is noted (`_Summaries`)."""
    if _SUMMARIES is not None and Path(path).name == SUMMARY_NAME:
        _SUMMARIES.replacing(Path(path))
    with written_atomically(path) as tmp:
        tmp.write_text(text)


def write_results(out_dir: Optional[Path], summary: dict, config: Any = None, as_json: bool = False) -> None:
    """Write summary.json (and config.yaml) into `out_dir`, each whole or not at all; print the
    summary as JSON when asked."""
    text = to_json(summary)
    if out_dir is not None:
        write_text_whole(out_dir / "summary.json", text + "\n")
        if config is not None:
            from datasets.config import dump_yaml

            write_text_whole(out_dir / "config.yaml", dump_yaml(config))
    if as_json:
        sys.stdout.write(text + "\n")


def dump_config_and_exit(config: Any) -> None:
    from datasets.config import dump_yaml

    sys.stdout.write(dump_yaml(config))
    raise typer.Exit()


class progress_bar:
    """Context manager yielding `update(done, total)` for library progress callbacks.

    Drawn on stderr with rich, so that `--json` output on stdout stays clean; silent when
    stderr is not a terminal unless `force` is set. A report ends the command's start-up
    (`guarded`'s started_by_progress).
    """

    def __init__(self, description: str, force: bool = False):
        self.description = description
        self.enabled = force or sys.stderr.isatty()

    def __enter__(self) -> Callable[[float, float], None]:
        if not self.enabled:
            return lambda done, total: started()
        from rich.console import Console
        from rich.progress import BarColumn, Progress, TimeRemainingColumn

        self._progress = Progress(
            "[progress.description]{task.description}", BarColumn(), "{task.percentage:>3.0f}%",
            TimeRemainingColumn(), console=Console(stderr=True), transient=True,
        )
        self._progress.start()
        self._task = self._progress.add_task(self.description, total=None)

        def update(done: float, total: float) -> None:
            started()
            self._progress.update(self._task, completed=done, total=total)

        return update

    def __exit__(self, *exc) -> None:
        if self.enabled:
            self._progress.stop()


NO_FIGURE = "-"   # what the table shows where summary.json has null (None, NaN, inf)


def table_cell(value) -> str:
    """A scalar figure as the summary table shows it: NO_FIGURE where summary.json has null."""
    import math

    import numpy as np

    if isinstance(value, np.generic):
        value = value.item()
    if value is None or (isinstance(value, float) and not math.isfinite(value)):
        return NO_FIGURE
    return f"{value:.4g}" if isinstance(value, float) else str(value)


def print_summary(title: str, summary: dict) -> None:
    """A person-readable two-column table of the top-level scalar figures of a summary."""
    from rich.console import Console
    from rich.table import Table

    table = Table(title=title, show_header=False)
    for key, value in summary.items():
        if not isinstance(value, (dict, list)):
            table.add_row(str(key), table_cell(value))
    Console().print(table)
