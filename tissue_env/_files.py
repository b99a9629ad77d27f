"""Files the package writes for later reading, and folders one process at a time.

Every such file is written to a temporary name in its own folder and then renamed over the target
(``os.replace``, atomic on POSIX and Windows): a reader, or a process killed at any point of the write,
finds the old file or the new one, never a part of either.  :func:`folder_lock` holds an exclusive
``fcntl.flock`` on a folder so that a second process on the same run folder is refused with a message
instead of sharing it (the lock goes with the process: a killed holder leaves no stale lock).
"""
from __future__ import annotations

import contextlib
import json
import os
import zipfile
from pathlib import Path


class FolderLockedError(RuntimeError):
    """Another process holds the folder's lock (:func:`folder_lock`)."""


class ModelFileError(ValueError):
    """A model file, its sidecar JSON or its normalisation statistics cannot be used as they are; the message
    names the file and what is wrong (re-exported as ``agents.ModelFileError``)."""


def check_model_zip(p):
    """Check that ``p`` is a complete zip holding what SB3's ``save()`` writes, before SB3 (whose answers are an
    AssertionError or a torch RuntimeError) reads it.  This finds broken files, not hostile ones.

    :param p: the path of the model ``.zip``.
    :raises ModelFileError: not a readable zip, a damaged member (CRC), or no ``data`` / ``policy.pth``.
    """
    try:
        with zipfile.ZipFile(p) as z:
            names = set(z.namelist())
            bad = z.testzip()
    except Exception as e:   # BadZipFile, EOFError, NotImplementedError (a damaged compression field), ...
        raise ModelFileError(f"{p}: not a readable zip archive ({type(e).__name__}: {e}): truncated, or not a "
                             f"model saved by SB3") from None
    if bad is not None:
        raise ModelFileError(f"{p}: member {bad!r} is damaged (its CRC does not match): truncated or corrupt")
    missing = sorted({"data", "policy.pth"} - names)
    if missing:
        raise ModelFileError(f"{p}: lacks {missing}: truncated, or not a zip written by an SB3 model's save()")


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
    """Hold an exclusive lock on ``folder`` itself (``fcntl.flock`` on the directory: no lock file is left
    in it) for the block.

    :param folder: the folder (created if absent).
    :param what: what the folder is, for the message (e.g. "the zoo run").
    :returns: a context manager.
    :raises FolderLockedError: another process (or another open of it in this one) holds the lock; the
        message names the folder.  The lock goes with its process: a killed holder leaves none behind.
    """
    folder = Path(folder)
    folder.mkdir(parents=True, exist_ok=True)
    try:
        import fcntl
    except ModuleNotFoundError:   # not POSIX: no lock (docs/trust.md says so)
        yield
        return
    fd = os.open(folder, os.O_RDONLY)
    try:
        try:
            fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except BlockingIOError:
            raise FolderLockedError(f"{folder}: {what} is in use by another process (it holds a lock on the "
                                    f"folder); allowed: one process per folder: wait for it to end, or give "
                                    f"another --out") from None
        yield
    finally:
        os.close(fd)
