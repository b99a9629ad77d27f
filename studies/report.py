"""How a study writes what it found: one header (title, command, machine,
date) and one way to write tables and files, the same in every study."""
from __future__ import annotations

import datetime
import os
import platform
from collections.abc import Iterable, Sequence
from pathlib import Path

from tissue_env.cli import progress, say  # noqa: F401  (one progress bar for studies and training)


def cpu_name() -> str:
    """The CPU model from /proc/cpuinfo (or what :mod:`platform` knows)."""
    try:
        with open("/proc/cpuinfo") as fh:
            for line in fh:
                if line.startswith("model name"):
                    return line.split(":", 1)[1].strip()
    except OSError:
        pass
    return platform.processor() or "unknown"


def machine() -> str:
    """One line naming the machine and the versions that matter for timings."""
    import numba
    import numpy as np

    return (f"{cpu_name()}, {os.cpu_count()} cores, Python {platform.python_version()}, numba {numba.__version__}, "
            f"numpy {np.__version__}")


def today() -> str:
    return datetime.datetime.now(datetime.timezone.utc).strftime("%Y-%m-%d")


def header(title: str, command: str, *about: str) -> list[str]:
    """The top of every study report: ``# title``, then the command that made
    it, the machine and the date, then the study's own description lines."""
    lines = [f"# {title}", "", f"Command: `{command}`  ", f"Machine: {machine()}; {today()} (UTC).", ""]
    if about:
        lines += [" ".join(about), ""]
    return lines


def table(columns: Sequence[str], rows: Iterable[Sequence[object]]) -> list[str]:
    """A Markdown table; cells are written as given (format them first)."""
    out = ["| " + " | ".join(columns) + " |", "|" + "---|" * len(columns)]
    out += ["| " + " | ".join(str(c) for c in r) + " |" for r in rows]
    return out


def write(path: str | os.PathLike, lines: Sequence[str], echo: bool = False) -> Path:
    """Write a report (one line per item, trailing newline); create its folder."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_text("\n".join(lines) + "\n")
    if echo:
        print("\n".join(lines))
    print(f"wrote {path}")
    return path
