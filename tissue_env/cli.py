"""One command-line convention for every study.

Every study's parser comes from :func:`parser`: the module's docstring as its
help, ``--out`` (the folder for results, default ``results``), and on request
``--workers``, the sweep backend options (``--backend``, ``--address``,
``--cpus-per-run``) and ``--runs`` (the folder of a resumable study's
finished runs, under ``runs/`` in the repository: docs/studies.md).  :func:`parse` keeps the command as it was typed
(``args.command``, written at the top of the report) so that every report
says how to make it again.
"""
from __future__ import annotations

import argparse
import sys
from collections.abc import Iterable, Iterator, Sequence
from typing import TypeVar

from tissue_env.sweep import add_arguments as add_sweep_arguments

T = TypeVar("T")


def parser(doc: str | None, *, workers: bool = False, sweep: bool = False,
           out: str | None = "results", runs: str | None = None) -> argparse.ArgumentParser:
    """A study's argument parser.

    :param doc: the study's description (its module docstring).
    :param workers: add ``--workers`` (default 2).
    :param sweep: add the sweep backend options (``--backend``, ``--address``, ``--cpus-per-run``).
    :param out: the default of ``--out`` (None: no ``--out``).
    :param runs: the default of ``--runs``, the folder where the study's runs are kept as they finish, so
        that a stopped study resumes (None: no ``--runs``).
    :returns: the parser.
    """
    ap = argparse.ArgumentParser(description=doc, formatter_class=argparse.RawDescriptionHelpFormatter)
    if out is not None:
        ap.add_argument("--out", default=out, help=f"folder for the results (default: {out})")
    if runs is not None:
        ap.add_argument("--runs", default=runs,
                        help=f"folder of the finished runs, reused when the study runs again (default: {runs})")
    if workers:
        ap.add_argument("--workers", type=int, default=2, help="worker processes (default: 2)")
    if sweep:
        add_sweep_arguments(ap)
    return ap


def parse(ap: argparse.ArgumentParser, script: str, argv: Sequence[str] | None = None) -> argparse.Namespace:
    """Parse ``argv`` (default: the process's arguments) and record
    ``args.command``: ``python <script> <arguments>``.

    :param ap: the parser (:func:`parser`).
    :param script: the script's path as a user types it.
    :param argv: the arguments (None: the process's).
    :returns: the parsed arguments, with ``command``.
    """
    argv = list(sys.argv[1:] if argv is None else argv)
    args = ap.parse_args(argv)
    args.command = " ".join(["python", script, *argv])
    return args


def progress(items: Iterable[T], desc: str, total: int | None = None, unit: str = "run") -> Iterator[T]:
    """A progress bar over ``items`` (tqdm, on stderr; output lines go through
    :func:`say` so that they do not break the bar).

    :param items: what to iterate over.
    :param desc: the bar's label.
    :param total: the number of items (None: ``len(items)`` where it has one).
    :param unit: the unit the bar counts.
    :returns: an iterator over ``items``.
    """
    from tqdm import tqdm

    yield from tqdm(items, desc=desc, total=total, unit=unit, dynamic_ncols=True)


def say(text: str) -> None:
    """Print a line above any progress bar.

    :param text: the line.
    """
    from tqdm import tqdm

    tqdm.write(text)
