"""Every results/*.md says, on its "Command:" line, how it was made; that
command has to run today: the module exists and its parser accepts every
argument as written (options, their values and their types).

The parser is caught, not guessed: ``main([])`` of the study is called with
``argparse.ArgumentParser.parse_args`` replaced by one that raises with the
parser in hand, so nothing of the study runs; the command's own arguments are
then parsed by that parser for real (an unknown option, a missing value or a
value of the wrong type is argparse's error, which the test reports).
"""
from __future__ import annotations

import argparse
import contextlib
import importlib
import importlib.util
import io
import re
import shlex
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
RESULTS = sorted((ROOT / "results").glob("*.md"))
COMMAND = re.compile(r"^Command:\s*`([^`]+)`", re.M)
MODULE_ROOTS = ("studies.", "tissue_env.training.")


class _Caught(Exception):
    def __init__(self, parser):
        super().__init__("parser caught")
        self.parser = parser


def command_of(path: Path) -> str:
    """The first backticked command on the report's "Command:" line."""
    m = COMMAND.search(path.read_text())
    if m is None:
        raise AssertionError(f"{path.name}: no 'Command: `...`' line")
    return m.group(1).strip()


def split_command(path: Path, command: str) -> tuple[str, list[str]]:
    """(module, arguments) of ``python -m <module> <arguments>``."""
    words = shlex.split(command)
    if len(words) < 3 or words[0] != "python" or words[1] != "-m":
        raise AssertionError(f"{path.name}: command {command!r} is not 'python -m <module> ...' "
                             f"(scripts/ is gone: studies run as python -m studies.<job>.<name>)")
    module = words[2]
    if not module.startswith(MODULE_ROOTS):
        raise AssertionError(f"{path.name}: module {module!r} is neither a study nor a trainer "
                             f"(allowed: {', '.join(r + '<name>' for r in MODULE_ROOTS)})")
    return module, words[3:]


def parser_of(module: str) -> argparse.ArgumentParser:
    """The parser ``module.main`` builds, caught at its parse_args."""
    if importlib.util.find_spec(module) is None:
        raise AssertionError(f"no module {module}")
    mod = importlib.import_module(module)
    original = argparse.ArgumentParser.parse_args

    def catch(self, args=None, namespace=None):
        raise _Caught(self)

    argparse.ArgumentParser.parse_args = catch
    try:
        mod.main([])
    except _Caught as got:
        return got.parser
    finally:
        argparse.ArgumentParser.parse_args = original
    raise AssertionError(f"{module}.main([]) returned without parsing arguments")


def check(path: Path) -> None:
    """Raise AssertionError naming the report and what in its command fails."""
    command = command_of(path)
    module, argv = split_command(path, command)
    parser = parser_of(module)
    err = io.StringIO()
    try:
        with contextlib.redirect_stderr(err):
            parser.parse_args(argv)
    except SystemExit as e:
        raise AssertionError(f"{path.name}: {module} refuses {argv}: {err.getvalue().strip()}") from e


@pytest.mark.parametrize("path", RESULTS, ids=[p.name for p in RESULTS])
def test_command_line_runs(path):
    check(path)


def test_check_catches_a_stale_command(tmp_path):
    """The check itself: a moved script, an unknown module and an option a
    study does not have are each refused, a good command passes."""
    cases = {
        "moved.md": "python scripts/bench_env.py",
        "nomodule.md": "python -m studies.speed.no_such_study",
        "option.md": "python -m studies.tasks.therapy_screen --seeds 10",
        "value.md": "python -m studies.speed.throughput --rounds seven",
    }
    for name, cmd in cases.items():
        p = tmp_path / name
        p.write_text(f"# x\n\nCommand: `{cmd}`  \n")
        with pytest.raises(AssertionError):
            check(p)
    ok = tmp_path / "ok.md"
    ok.write_text("# x\n\nCommand: `python -m studies.speed.throughput --rounds 7`; more text\n")
    check(ok)
