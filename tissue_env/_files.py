"""Files the package writes for later reading, and folders one process at a time.

Every such file is written to a temporary name in its own folder and then renamed over the target
(``os.replace``, atomic on POSIX and Windows): a reader, or a process killed at any point of the write,
finds the old file or the new one, never a part of either.  :func:`folder_lock` holds an exclusive
``fcntl.flock`` on ``<folder>/.lock`` so that a second process on the same run folder is refused with a
message instead of sharing it (the lock goes with the process: a killed holder leaves no stale lock).
"""
from __future__ import annotations

import contextlib
import json
import os
from pathlib import Path


class FolderLockedError(RuntimeError):
    """Another process holds the folder's lock (:func:`folder_lock`)."""


def _tmp_name(path: Path) -> Path:
    return path.with_name(f".{path.name}.{os.getpid()}.tmp{path.suffix}")


def _fsync(path: Path):
    try:
        fd = os.open(path, os.O_RDONLY)
    except OSError:
        return
    try:
        os.fsync(fd)
    except OSError:
        pass
    finally:
        os.close(fd)


@contextlib.contextmanager
def atomic_path(path):
    """A temporary path beside ``path`` for a writer that takes a file name (``torch.save``, SB3's
    ``model.save``, ``np.savez``); renamed over ``path`` when the block ends without an exception, removed
    otherwise.  The temporary name keeps ``path``'s suffix (SB3 appends ``.zip`` to a name without it).

    :param path: the file to write.
    :returns: a context manager yielding the temporary :class:`~pathlib.Path`.
    """
    path = Path(path)
    tmp = _tmp_name(path)
    try:
        yield tmp
        _fsync(tmp)
        os.replace(tmp, path)
    finally:
        with contextlib.suppress(FileNotFoundError):
            tmp.unlink()


def write_bytes(path, data: bytes):
    """Write ``data`` to ``path`` atomically (a temporary name, then ``os.replace``).

    :param path: the file to write.
    :param data: its content.
    """
    with atomic_path(path) as tmp:
        with open(tmp, "wb") as fh:
            fh.write(data)


def write_text(path, text: str):
    """Write ``text`` (UTF-8) to ``path`` atomically.

    :param path: the file to write.
    :param text: its content.
    """
    write_bytes(path, text.encode("utf-8"))


def write_json(path, obj, **dumps):
    """Write ``obj`` as JSON to ``path`` atomically (``dumps``: :func:`json.dumps` options).

    :param path: the file to write.
    :param obj: a JSON-able object.
    """
    write_text(path, json.dumps(obj, **dumps))


def copy_file(src, dst):
    """Copy ``src`` to ``dst`` atomically (``dst`` is the old file or the whole copy, never a part).

    :param src: the file to copy.
    :param dst: where the copy goes.
    """
    import shutil

    with atomic_path(dst) as tmp:
        shutil.copyfile(src, tmp)


@contextlib.contextmanager
def folder_lock(folder, what="this folder"):
    """Hold an exclusive lock on ``folder`` (``<folder>/.lock``, ``fcntl.flock``) for the block.

    :param folder: the folder (created if absent).
    :param what: what the folder is, for the message (e.g. "the zoo run").
    :returns: a context manager.
    :raises FolderLockedError: another process holds the lock; the message names the folder and the lock
        file (the lock is released when its process ends, so a killed process leaves none behind).
    """
    folder = Path(folder)
    folder.mkdir(parents=True, exist_ok=True)
    lock = folder / ".lock"
    fh = open(lock, "a+")
    try:
        try:
            import fcntl
        except ModuleNotFoundError:   # not POSIX: no lock (documented in docs/trust.md)
            fcntl = None
        if fcntl is not None:
            try:
                fcntl.flock(fh.fileno(), fcntl.LOCK_EX | fcntl.LOCK_NB)
            except BlockingIOError:
                fh.seek(0)
                holder = fh.read().strip() or "another process"
                raise FolderLockedError(
                    f"{folder}: {what} is in use by {holder} (it holds {lock}); allowed: one process per folder: "
                    f"wait for it to end, or give another --out") from None
            fh.seek(0)
            fh.truncate()
            fh.write(f"process {os.getpid()}")
            fh.flush()
        yield
    finally:
        fh.close()
