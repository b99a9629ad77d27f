"""The docs site builds with ``mkdocs build --strict`` (a broken link or
anchor, a page missing from the nav's files, an API entry that no longer
resolves all fail it), and the README and the task cards show their pictures."""
import importlib.util
import os
import re
import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
PICTURES = ["invasion.gif"] + [f"task_{t}.png" for t in ("resistance", "toxicity", "collateral", "hidden")]


def _need_mkdocs():
    if importlib.util.find_spec("mkdocs") is None:
        if os.environ.get("CI"):
            pytest.fail("mkdocs is missing: CI installs the 'test' extra, which includes it")
        pytest.skip("mkdocs not installed (pip install -e '.[docs]')")


def test_strict_build(tmp_path):
    _need_mkdocs()
    site = tmp_path / "site"
    env = dict(os.environ, NO_MKDOCS_2_WARNING="1")
    cmd = [sys.executable, "-m", "mkdocs", "build", "--strict", "--config-file", str(ROOT / "mkdocs.yml"),
           "--site-dir", str(site)]
    res = subprocess.run(cmd, cwd=ROOT, env=env, capture_output=True, text=True, timeout=300)
    assert res.returncode == 0, res.stdout[-4000:] + res.stderr[-4000:]
    for name in PICTURES:
        assert (site / "img" / name).is_file(), name
    tasks = (site / "tasks" / "index.html").read_text()
    for name in PICTURES[1:]:
        assert f"img/{name}" in tasks, name
    assert "tissue_env.sim.Tissue" in (site / "api" / "sim" / "index.html").read_text()
    assert (site / "results" / "discrimination" / "index.html").is_file()   # ../results/ links land on the site


def test_pictures_committed_and_shown():
    for name in PICTURES:
        p = ROOT / "docs" / "img" / name
        assert p.is_file() and 0 < p.stat().st_size < 2_000_000, name
    readme = (ROOT / "README.md").read_text()
    first = re.search(r"!\[[^\]]*\]\(([^)]+)\)", readme)
    assert first and first.group(1) == "docs/img/invasion.gif"
    assert readme.index(first.group(0)) < readme.index("## ")   # before the first section


def test_sphinx_roles_become_code():
    spec = importlib.util.spec_from_file_location("mkdocs_hooks", ROOT / "scripts" / "mkdocs_hooks.py")
    if importlib.util.find_spec("griffe") is None:
        pytest.skip("griffe not installed (the 'docs' extra)")
    hooks = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(hooks)
    assert hooks.plain_roles("see :class:`~tissue_env.sim.Tissue` and :meth:`a.b`") == "see `Tissue` and `a.b`"


def test_pictures_study_draws_a_task_card(tmp_path):
    """The script behind the pictures runs (one task card's picture, no GIF: a few seconds)."""
    import matplotlib  # noqa: F401  ([test] installs it)
    from PIL import Image

    from studies.tasks import pictures

    pictures.main(["--out", str(tmp_path), "--no-gif", "--tasks", "collateral"])
    with Image.open(tmp_path / "task_collateral.png") as im:
        assert im.info["Description"].startswith("python -m studies.tasks.pictures")
        assert im.size[0] > 1000
