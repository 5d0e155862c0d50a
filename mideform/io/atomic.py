"""One atomic writer for every file mideform writes (meshes, images, JSON, logs, checkpoints).

The data goes to a temporary file next to the target, is flushed to disk (fsync), and is then
renamed onto the target, so a crash or a kill part-way leaves the old file (or none), never a
half-written one. The file gets the permissions a plain ``open(path, "w")`` would give (0666
less the umask), and missing parent folders are created.
"""
from __future__ import annotations

import os
import secrets
from pathlib import Path
from typing import Callable

__all__ = ["atomic_write", "atomic_write_bytes", "WriteError"]


class WriteError(OSError):
    """A file cannot be written where asked; one line naming the folder and the reason."""


def atomic_write(path, write: Callable[[str], None]) -> Path:
    """Run ``write(tmp)`` on a temporary file next to ``path``, fsync it, rename it onto ``path``.

    path : str or Path, the target; write : a function that writes the file named by its argument.
    Returns ``path`` as a Path. Raises WriteError when the folder cannot be made or written in.
    """
    path = Path(path)
    folder = path.parent
    try:
        folder.mkdir(parents=True, exist_ok=True)
    except OSError as e:
        raise WriteError(f"{path}: cannot create folder {str(folder)!r} ({e.strerror}); choose another place") from None
    tmp = folder / f".{path.name}.{secrets.token_hex(4)}.tmp"
    try:
        # os.open with mode 0o666 lets the umask decide permissions, like a plain open();
        # tempfile.mkstemp would make the file 0600
        os.close(os.open(tmp, os.O_WRONLY | os.O_CREAT | os.O_EXCL, 0o666))
    except OSError as e:
        raise WriteError(f"{path}: cannot write in {str(folder)!r} ({e.strerror}); choose another folder") from None
    try:
        write(str(tmp))
        with open(tmp, "rb+") as f:
            os.fsync(f.fileno())
        os.replace(tmp, path)
    except BaseException:
        tmp.unlink(missing_ok=True)
        raise
    return path


def atomic_write_bytes(path, data: bytes) -> Path:
    """Write ``data`` (bytes) to ``path`` atomically; see ``atomic_write``."""

    def write(tmp: str) -> None:
        with open(tmp, "wb") as f:
            f.write(data)

    return atomic_write(path, write)
