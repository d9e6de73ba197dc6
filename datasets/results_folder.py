"""The results folder of a command: -o or results/<command>-<timestamp>/ with `latest` beside it.

Under `cli_common.guarded` the folders a run opens are tracked (`tracking` ... `settle`): one it
made and left empty is removed, `latest` moves only to one that holds the run's files, and an -o
folder that also holds an earlier run's files is said to.
"""

from __future__ import annotations

from datetime import datetime
from pathlib import Path
from typing import Optional

import typer

from datasets.atomic_write import PARTIAL_NAME
from datasets.errors import DatasetError


def _make_folder(folder: Path) -> None:
    """mkdir -p, a failure named as the results folder (a bare OSError names neither -o nor the cause)."""
    if folder.exists() and not folder.is_dir():
        raise DatasetError(f"cannot make results folder {folder}: a file of that name exists")
    try:
        folder.mkdir(parents=True, exist_ok=True)
    except OSError as exc:
        raise DatasetError(f"cannot make results folder {folder}: {exc.strerror or exc}") from None


# The results folders a guarded command opened: (folder, made by this run, its `latest` link or None).
_OPENED: list | None = None


def tracking() -> list | None:
    """Start tracking the folders a command opens; returns the outer command's list, for `settle`."""
    global _OPENED
    outer, _OPENED = _OPENED, []
    return outer


def settle(command: str, outer: list | None, started_s: float | None = None) -> None:
    """End the tracking `tracking` began (the outer list in force again) and settle the folders opened."""
    global _OPENED
    opened, _OPENED = _OPENED, outer
    _settle_results_folders(command, opened, started_s)


def _settle_results_folders(command: str, opened: list, started_s: float | None = None) -> None:
    """After a command: a folder this run made and left empty (a refusal before any file) is removed,
    and `latest` moves only to a folder that holds the run's files, so that it keeps leading to the
    last results. After a run that succeeded (`started_s`: when it started), an -o folder that also
    holds files it did not write is said to (a failure stays its one line)."""
    for folder, made, latest in opened:
        try:
            if made and folder.is_dir() and not any(folder.iterdir()):
                folder.rmdir()
            elif latest is not None and folder.is_dir():
                _point(latest, folder)
            elif not made and started_s is not None and folder.is_dir():
                _warn_earlier_files(command, folder, started_s)
        except OSError as exc:  # after the command's own outcome: said, not raised over it
            typer.echo(f"{command}: warning: cannot settle results folder {folder}: {exc.strerror or exc}", err=True)


def _warn_earlier_files(command: str, folder: Path, started_s: float) -> None:
    """A run into an existing folder replaces the files it writes; the rest (another session count's
    trajectory_session<N>.tum, loop_closures.csv of a longer drive, another command's files) would
    pass for this run's. Said when the run wrote there."""
    modified = {p.name: p.lstat().st_mtime for p in sorted(folder.iterdir())}
    # 2 s of slack: file systems that keep whole seconds would date this run's first files earlier
    earlier = [name for name, mtime in modified.items() if mtime < started_s - 2.0]
    if not earlier or not any(mtime >= started_s for mtime in modified.values()):
        return
    names = ", ".join(earlier[:5]) + (", ..." if len(earlier) > 5 else "")
    typer.echo(f"{command}: warning: {folder} also holds {len(earlier)} file{'s' * (len(earlier) > 1)} this run "
               f"did not write (an earlier run's?): {names}", err=True)


def _point(latest: Path, folder: Path) -> None:
    if latest.is_symlink() or latest.exists():
        latest.unlink()
    latest.symlink_to(folder.name)


def results_dir(command: str, output: Optional[Path]) -> Path:
    """The folder a command writes to: `output`, or results/<command>-<timestamp>/ with `latest` beside
    it (under `guarded`, once the run has written there; see `_settle_results_folders`)."""
    if output is not None:
        output = Path(output)
        made = not output.is_dir()
        _make_folder(output)
        remove_stale_partials(output)
        if _OPENED is not None:
            _OPENED.append((output, made, None))
        return output
    root = Path("results")
    stamp = datetime.now().strftime("%Y%m%d-%H%M%S")
    out = root / f"{command}-{stamp}"
    suffix = 1
    while out.exists():
        out = root / f"{command}-{stamp}-{suffix}"
        suffix += 1
    _make_folder(out)
    if _OPENED is None:  # a library caller: pointed at once
        _point(root / "latest", out)
    else:
        _OPENED.append((out, True, root / "latest"))
    return out


def remove_stale_partials(folder: Path) -> list[str]:
    """Remove the temporary files a run killed outright while writing (SIGKILL, power loss) left in
    `folder`, before a command writes there again; returns their names. A run that ends any other
    way removes its own. Done when a command opens the folder rather than per file written, so that
    a partial of a file the new run does not write goes too; a second command writing the same
    folder at the same moment would lose its file in progress, but two such runs overwrite each
    other's results anyway."""
    stale = sorted(p for p in Path(folder).iterdir() if PARTIAL_NAME.match(p.name) and p.is_file())
    for path in stale:
        path.unlink(missing_ok=True)
    return [p.name for p in stale]
