"""The layers and their one-way imports (DESIGN.md §1), and one source for each shared fact.

Layers, lowest first: ``tissue_env.sim`` (numpy and numba only), ``tissue_env.envs`` (and the package root,
which registers the ids), the libraries over the envs (``tissue_env.evaluation``, ``sweep``, ``cli``,
``offline``, ``training``, ``hyperparams``), ``agents``, and ``studies`` (the repository's studies, not
shipped).  A module imports only from its own layer or below; the check reads every import statement, those
inside functions included, so a lazy import cannot hide an upward one."""
from __future__ import annotations

import ast
import json
import re
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
LAYERS = [
    ("tissue_env.sim", "tissue_env._files", "tissue_env._checks", "tissue_env._workers"),
    ("tissue_env.envs", "tissue_env"),
    ("tissue_env.evaluation", "tissue_env.sweep", "tissue_env.cli", "tissue_env.offline", "tissue_env.training",
     "tissue_env.hyperparams"),
    ("agents",),
    ("studies",),
]
# what the simulator knows nothing of (DESIGN.md §1: no Gymnasium, RL, plotting)
SIM_FORBIDDEN = ("gymnasium", "pettingzoo", "torch", "stable_baselines3", "sb3_contrib", "matplotlib", "ray",
                 "minari")


def layer_of(module: str) -> int | None:
    """The layer of a dotted module name (the longest matching prefix), None for third-party modules."""
    best, depth = None, -1
    for i, prefixes in enumerate(LAYERS):
        for p in prefixes:
            if (module == p or module.startswith(p + ".")) and p.count(".") > depth:
                best, depth = i, p.count(".")
    return best


def module_name(path: Path, root: Path) -> str:
    parts = list(path.relative_to(root).with_suffix("").parts)
    if parts[-1] == "__init__":
        parts = parts[:-1]
    return ".".join(parts)


def imports(path: Path, root: Path):
    """(line, imported module) of every import in a file, relative imports resolved."""
    me = module_name(path, root)
    package = me if path.name == "__init__.py" else me.rpartition(".")[0]
    for node in ast.walk(ast.parse(path.read_text(), str(path))):
        if isinstance(node, ast.Import):
            for a in node.names:
                yield node.lineno, a.name
        elif isinstance(node, ast.ImportFrom):
            if node.level:
                base = package.split(".")
                base = base[: len(base) - node.level + 1]
                mod = ".".join(base + ([node.module] if node.module else []))
            else:
                mod = node.module
            yield node.lineno, mod
            for a in node.names:   # "from pkg import submodule" imports pkg.submodule
                yield node.lineno, f"{mod}.{a.name}"


def violations(root: Path, folders=("tissue_env", "agents", "studies")):
    """Every import of a module from a higher layer, and every import the simulator must not make."""
    out = []
    for folder in folders:
        for path in sorted((root / folder).rglob("*.py")):
            me = module_name(path, root)
            mine = layer_of(me)
            seen = set()
            for line, mod in imports(path, root):
                theirs = layer_of(mod)
                where = f"{path.relative_to(root)}:{line}"
                if theirs is not None and mine is not None and theirs > mine and (line, "up") not in seen:
                    seen.add((line, "up"))
                    out.append(f"{where}: {me} (layer {mine}) imports {mod} (layer {theirs})")
                if mine == 0 and mod.split(".")[0] in SIM_FORBIDDEN and (line, "sim") not in seen:
                    seen.add((line, "sim"))
                    out.append(f"{where}: the simulator imports {mod}")
    return out


def test_imports_run_one_way_between_the_layers():
    assert violations(ROOT) == []


def test_the_contract_catches_an_upward_import(tmp_path):
    """The checker itself: an upward import planted in a copy of a module, lazy or at the top, is found."""
    for folder, name, planted in [("tissue_env/offline", "x.py", "def f():\n    from agents import NoTherapy\n"),
                                  ("tissue_env/sim", "y.py", "import gymnasium\n"),
                                  ("tissue_env/envs", "z.py", "from ..training import zoo\n")]:
        (tmp_path / folder).mkdir(parents=True, exist_ok=True)
        (tmp_path / folder / name).write_text(planted)
    found = violations(tmp_path, folders=("tissue_env",))
    assert len(found) == 3, found
    assert any("imports agents" in f for f in found) and any("simulator imports gymnasium" in f for f in found)
    assert any("tissue_env.training" in f for f in found)


def test_nothing_shipped_reads_a_path_of_the_repository():
    """A shipped module may find files beside itself (package data), never above the package: installed from a
    wheel, the repository's results/ and tests/ are not there."""
    bad = []
    for folder in ("tissue_env", "agents"):
        for path in sorted((ROOT / folder).rglob("*.py")):
            depth = len(path.relative_to(ROOT).parts) - 1   # folders between the file and the repository root
            for n, line in enumerate(path.read_text().splitlines(), 1):
                for m in re.finditer(r"__file__\)(?:\.resolve\(\))?\.parents\[(\d+)\]", line):
                    if int(m.group(1)) >= depth:
                        bad.append(f"{path.relative_to(ROOT)}:{n}: {line.strip()}")
                if "__file__" in line and re.search(r"\.parent\.parent|\"results\"|'results'", line):
                    bad.append(f"{path.relative_to(ROOT)}:{n}: {line.strip()}")
    assert bad == []


def test_the_task_list_is_written_once():
    """The benchmark's task names appear as one tuple, in tissue_env.envs.catalog (from the task cards)."""
    from tissue_env.envs.catalog import THERAPY_TASKS

    written = []
    for folder in ("tissue_env", "agents", "studies"):
        for path in sorted((ROOT / folder).rglob("*.py")):
            for node in ast.walk(ast.parse(path.read_text())):
                if isinstance(node, ast.Tuple) and len(node.elts) == len(THERAPY_TASKS) and all(
                        isinstance(e, ast.Constant) for e in node.elts):
                    if set(e.value for e in node.elts) == set(THERAPY_TASKS):
                        written.append(f"{path.relative_to(ROOT)}:{node.lineno}")
    assert written == []


def test_the_best_constants_shipped_are_the_discrimination_study_s():
    """The package data behind agents' clinics and every baseline (tissue_env/envs/best_constants.json) is what
    the discrimination study chose on validation patients (results/discrimination.json): one truth, written by
    the study, readable from a wheel."""
    from tissue_env.envs.catalog import THERAPY_TASKS, best_constant

    saved = json.loads((ROOT / "results" / "discrimination.json").read_text())
    assert set(saved) == set(THERAPY_TASKS)
    for name in THERAPY_TASKS:
        assert best_constant(name) == [float(x) for x in saved[name]["row"]["best_constant"]], name
    with pytest.raises(ValueError, match="allowed"):
        best_constant("no-such-task")


def test_best_constants_are_written_whole_where_the_study_says(tmp_path):
    """catalog.write_best_constants writes the file it is given (the package never writes into itself), whole,
    and what it writes reads back as JSON."""
    from tissue_env.envs.catalog import write_best_constants

    rows = {"toxicity": {"best_constant": [0.2], "chosen_on": "x", "command": "y"}}
    p = write_best_constants(rows, tmp_path / "best_constants.json")
    assert json.loads(p.read_text()) == rows and [q.name for q in tmp_path.iterdir()] == ["best_constants.json"]


def _raised_texts(path):
    """(line, text) of every exception raised in ``path`` whose message is a string built in place."""
    for node in ast.walk(ast.parse(path.read_text())):
        if isinstance(node, ast.Raise) and isinstance(node.exc, ast.Call) and node.exc.args:
            arg = node.exc.args[0]
            if isinstance(arg, (ast.JoinedStr, ast.Constant)):
                yield node.lineno, ast.unparse(arg)


def test_a_refused_value_is_worded_in_one_place():
    """Every "<field> = <value> is invalid; allowed: ..." of the package is built by tissue_env._checks.invalid
    (one format: the value shown the same way, long values cut the same way), none by hand."""
    from tissue_env._checks import invalid
    from tissue_env._files import ModelFileError

    by_hand = [f"{path.relative_to(ROOT)}:{n}: {text[:100]}"
               for folder in ("tissue_env", "agents") for path in sorted((ROOT / folder).rglob("*.py"))
               if path.name != "_checks.py"
               for n, text in _raised_texts(path) if re.search(r" = \{.*is invalid; allowed", text)]
    assert by_hand == []
    err = invalid("model.json: algo", "P" * 500, "one of ['PPO']", width=20, why="unknown", error=ModelFileError)
    assert isinstance(err, ModelFileError)
    assert str(err) == f"model.json: algo = {('P' * 500)!r:.20} (unknown) is invalid; allowed: one of ['PPO']"
