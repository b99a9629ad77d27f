"""The API pages show parameters: every public callable of the documented API names each of its parameters
in its docstring, in the style mkdocstrings is configured for (mkdocs.yml: ``docstring_style: sphinx``, so
``:param name:``; also ``:returns:`` and ``:raises X:``, which this test does not count).

The documented API is what the ``::: name`` entries of docs/api/*.md point at: a function, a class (its
constructor's parameters in the class docstring, since ``__init__`` is filtered from the pages, and each
public method defined in its body), or a module (the names in its ``__all__``, or without one, the public
functions and classes it defines; with ``members: false`` on the page too, as its exports are the API).

``ALLOWED`` lists, by the path a reader finds them at, the callables of modules other helpers are editing
that do not name their parameters yet.  It only shrinks: an entry that names its parameters now, or no
longer exists, fails :func:`test_the_allow_list_holds_only_current_offenders` until it is removed."""
from __future__ import annotations

import importlib
import inspect
import re
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
PARAM = re.compile(r":param\s+(?:[^:\n]*\s)?\\?\*{0,2}(\w+)\s*:")

# Public callables that do not yet name each of their parameters, in modules outside this change's reach
# (tissue_env.sim, tissue_env.offline, tissue_env.training, agents.loading, agents.offline).  Remove an
# entry when its docstring gains the missing ``:param`` lines; add none: new public API documents its
# parameters.
ALLOWED = {
}


def api_entries():
    """``(name, options)`` of every ``::: name`` entry of docs/api/*.md (options: the indented lines below)."""
    out = []
    for page in sorted((ROOT / "docs" / "api").glob("*.md")):
        lines = page.read_text().splitlines()
        for i, line in enumerate(lines):
            m = re.match(r":::\s+(\S+)", line)
            if m:
                opts = []
                for nxt in lines[i + 1:]:
                    if not nxt.startswith(" "):
                        break
                    opts.append(nxt.strip())
                out.append((m.group(1), opts))
    return out


def resolve(name):
    """The object at a dotted path: a module, or an attribute of the longest importable prefix."""
    parts = name.split(".")
    for k in range(len(parts), 0, -1):
        try:
            obj = importlib.import_module(".".join(parts[:k]))
        except ImportError:
            continue
        for p in parts[k:]:
            obj = getattr(obj, p)
        return obj
    raise ImportError(name)


def module_members(mod):
    """(name, object) of a module's public API: its ``__all__``, else the public classes and functions it
    defines (what mkdocstrings shows of it)."""
    names = getattr(mod, "__all__", None)
    if names is None:
        names = [n for n, o in vars(mod).items() if not n.startswith("_") and
                 (inspect.isclass(o) or inspect.isfunction(o)) and getattr(o, "__module__", None) == mod.__name__]
    return [(n, getattr(mod, n)) for n in names]


def params(fn, bound):
    """The names a docstring must give: every parameter but a method's ``self`` / ``cls``."""
    try:
        sig = inspect.signature(fn)
    except (TypeError, ValueError):   # a builtin's constructor (an exception class): nothing to name
        return []
    names = list(sig.parameters)
    return names[1:] if bound and names and names[0] in ("self", "cls") else names


def missing(doc, names):
    given = set(PARAM.findall(doc or ""))
    return [n for n in names if n not in given]


def callables(path, obj):
    """(path, missing parameter names) of a documented object and, for a class, its public methods."""
    if inspect.isclass(obj):
        init = obj.__dict__.get("__init__") or obj.__dict__.get("__new__")
        if init is None:
            sig_params = [] if obj.__init__ is object.__init__ else params(obj, bound=False)
        else:
            sig_params = params(init, bound=True)
        yield path, missing(obj.__doc__, sig_params)
        for n, m in vars(obj).items():
            if n.startswith("_") or isinstance(m, property):
                continue
            if isinstance(m, staticmethod):
                yield f"{path}.{n}", missing(m.__func__.__doc__, params(m.__func__, bound=False))
            elif isinstance(m, classmethod):
                yield f"{path}.{n}", missing(m.__func__.__doc__, params(m.__func__, bound=True))
            elif inspect.isfunction(m):
                yield f"{path}.{n}", missing(m.__doc__, params(m, bound=True))
    elif inspect.isfunction(obj):
        yield path, missing(obj.__doc__, params(obj, bound=False))


def offenders():
    """{path: missing parameter names} over the whole documented API."""
    out, seen = {}, set()
    for name, _ in api_entries():
        obj = resolve(name)
        items = module_members(obj) if inspect.ismodule(obj) else [(None, obj)]
        for n, o in items:
            path = name if n is None else f"{name}.{n}"
            if id(o) in seen:
                continue
            seen.add(id(o))
            for p, miss in callables(path, o):
                if miss:
                    out[p] = miss
    return out


def test_the_api_pages_name_every_parameter():
    bad = {p: m for p, m in offenders().items() if p not in ALLOWED}
    assert not bad, "public callables whose docstrings lack ':param NAME:' for:\n" + "\n".join(
        f"  {p}: {', '.join(m)}" for p, m in sorted(bad.items()))


def test_the_allow_list_holds_only_current_offenders():
    now = offenders()
    stale = sorted(set(ALLOWED) - set(now))
    assert not stale, f"these now name every parameter (or are gone): remove them from ALLOWED: {stale}"


def test_the_checker_finds_a_missing_parameter():
    def documented(a, b):
        """:param a: one.
        :param b: two."""

    def half(a, b):
        """:param a: one."""

    class Thing:
        """:param x: the thing's x."""

        def __init__(self, x, y=0):
            pass

        def go(self, speed):
            """:param int speed: how fast."""

    assert dict(callables("f", documented)) == {"f": []}
    assert dict(callables("g", half)) == {"g": ["b"]}
    assert dict(callables("Thing", Thing)) == {"Thing": ["y"], "Thing.go": []}
