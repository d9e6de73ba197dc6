"""Result files written whole or not at all.

A file is written under a temporary name in its own folder and then renamed over its final name
(`os.replace`, atomic within one file system), so a full disk or a killed run leaves the earlier
file or none, never a cut one that a later tool reads as a short map or trajectory.
"""

from __future__ import annotations

import os
import re
import secrets
from contextlib import contextmanager
from pathlib import Path
from typing import Iterator

from datasets.errors import DatasetError

# The temporary names `written_atomically` gives: '.map.1a2b3c4d.partial.pcd'
PARTIAL_NAME = re.compile(r"^\..+\.[0-9a-f]{8}\.partial(\.[^.]+)?$")


@contextmanager
def written_atomically(path, error: type[Exception] = DatasetError) -> Iterator[Path]:
    """A temporary path beside `path` for the block to write; once written it is synced to disk and
    becomes `path`. The temporary name keeps the suffix, for writers that choose the format by it.

    An OSError while writing (no space left, file too large, permission denied) becomes
    `error('cannot write <path>: <cause>')`; on any failure the temporary file is removed."""
    path = Path(path)
    tmp = path.with_name(f".{path.stem}.{secrets.token_hex(4)}.partial{path.suffix}")
    try:
        yield tmp
        _sync(tmp)  # a delayed write error (NFS, quota) surfaces here, before the rename
        os.replace(tmp, path)
    except OSError as exc:
        tmp.unlink(missing_ok=True)
        raise error(f"cannot write {path}: {exc.strerror or exc}") from None
    except BaseException:
        tmp.unlink(missing_ok=True)
        raise


def _sync(path: Path) -> None:
    fd = os.open(path, os.O_RDONLY)
    try:
        os.fsync(fd)
    finally:
        os.close(fd)
