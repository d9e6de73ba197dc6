"""What rosbags raises on unreadable input, and an exception's text as one line for a `DatasetError`."""

from __future__ import annotations

import sqlite3
import struct


def reader_errors() -> tuple[type[BaseException], ...]:
    """Everything rosbags (and the libraries beneath it) raises on unreadable input."""
    from rosbags.highlevel import AnyReaderError
    from rosbags.rosbag1 import ReaderError as Ros1ReaderError
    from rosbags.rosbag2 import ReaderError as Ros2ReaderError
    from rosbags.serde import SerdeError

    errors = [AnyReaderError, Ros1ReaderError, Ros2ReaderError, SerdeError, AssertionError, struct.error,
              sqlite3.Error, KeyError, IndexError, ValueError, EOFError, OSError, RuntimeError,
              ArithmeticError, TypeError,
              MemoryError]  # a corrupt length field can ask for an absurd allocation
    try:
        import apsw  # rosbags' sqlite3 storage

        errors.append(apsw.Error)
    except ImportError:
        pass
    errors.extend(_zstd_errors())
    return tuple(errors)


def _zstd_errors() -> list[type[BaseException]]:
    """The error of the zstd module rosbags decompresses with (MCAP chunks, ROS 2 messages): a damaged
    stream raises it, an Exception of its own."""
    try:
        from compression import zstd  # Python 3.14
    except ImportError:
        try:
            from backports import zstd
        except ImportError:
            return []
    return [zstd.ZstdError]


def one_line(exc: BaseException) -> str:
    """The exception's text with white space folded, at most 300 characters (its type name when empty)."""
    text = " ".join(str(exc).split()) or type(exc).__name__
    return text[:300]
