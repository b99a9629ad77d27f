"""The repository passes the linter configured in pyproject.toml ([tool.ruff]),
so that the one test command also checks style, imports and common bugs."""
import subprocess
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]


def test_ruff_check_passes():
    r = subprocess.run([sys.executable, "-m", "ruff", "check", "--no-cache", "."], cwd=ROOT, capture_output=True,
                       text=True)
    assert "No module named ruff" not in r.stderr, "ruff is missing: pip install -e '.[test]'"
    assert r.returncode == 0, f"ruff check found problems (fix with `ruff check --fix .`):\n{r.stdout}{r.stderr}"
