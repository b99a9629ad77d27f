"""Property fuzzing (hypothesis) of what a user or a file can hand the simulator.

Every input must end in one of two ways: a ``ValueError`` / ``SimulationError``
with a message, or a valid, finite state (:func:`check_valid`).  Never another
exception type, a signal, or a run past its time budget (:func:`budget`).

CI runs a small, derandomized sample (a few seconds per test).  A long run:
``pytest tests/test_fuzz.py --fuzz`` (or ``TISSUE_FUZZ=1``): random examples,
``TISSUE_FUZZ_EXAMPLES`` per test (default 2000).

To add a fuzz target (e.g. env configs or actions): write a strategy, call the
code under test through :func:`outcome`, and check what it returns with a
validity check of its own.
"""
from __future__ import annotations

import io
import json
import math
import os
import signal
import tempfile
from contextlib import contextmanager
from functools import lru_cache
from pathlib import Path

import numpy as np
import pytest

hypothesis = pytest.importorskip("hypothesis")
import _savefile_corrupt as corrupt  # noqa: E402  (tests/ is on sys.path under pytest's rootdir import mode)
from hypothesis import HealthCheck, event, given, settings  # noqa: E402
from hypothesis import strategies as st  # noqa: E402

from tissue_env.sim import MIN_CELLS, CellType, Growth, SimulationError, Tissue  # noqa: E402

LONG = os.environ.get("TISSUE_FUZZ", "") not in ("", "0")
BUDGET = 30.0  # seconds one example may take (far above the ~0.01-1 s they take): beyond it, a hang


def examples(ci):
    """``settings`` for a fuzz test: ``ci`` examples in CI (derandomized), many more with --fuzz."""
    n = int(os.environ.get("TISSUE_FUZZ_EXAMPLES", "2000")) if LONG else ci
    return settings(max_examples=n, deadline=None, derandomize=not LONG, print_blob=True,
                    suppress_health_check=[HealthCheck.too_slow, HealthCheck.data_too_large])


class Hang(BaseException):
    """An example ran past its budget (BaseException: no ``except Exception`` in the code under test eats it)."""


@contextmanager
def budget(seconds=BUDGET):
    """Raise :class:`Hang` in this (main) thread after ``seconds``.  The step loop returns to Python every
    CHUNK_CELL_STEPS cell-steps, so even a long compiled run is interrupted."""
    def on_alarm(signum, frame):
        raise Hang(f"over its budget of {seconds:g} s")

    old = signal.signal(signal.SIGALRM, on_alarm)
    signal.setitimer(signal.ITIMER_REAL, seconds)
    try:
        yield
    finally:
        signal.setitimer(signal.ITIMER_REAL, 0)
        signal.signal(signal.SIGALRM, old)


REFUSED = object()


def outcome(fn, *args, **kwargs):
    """``fn(*args, **kwargs)`` under the budget: its result, or REFUSED when it raised ValueError /
    SimulationError with a message.  Anything else propagates (and fails the test)."""
    name = getattr(fn, "__qualname__", str(fn))
    try:
        with budget():
            r = fn(*args, **kwargs)
    except (ValueError, SimulationError) as e:
        assert str(e).strip(), f"{type(e).__name__} without a message"
        event(f"{name}: refused ({type(e).__name__})")  # shown by --hypothesis-show-statistics
        return REFUSED
    event(f"{name}: ok")
    return r


def check_valid(t):
    """A valid, finite tissue: areas positive and tiling the box, finite positions, forces and energy."""
    a = t.areas()
    box = t.box
    assert np.all(np.isfinite(a)) and np.all(a > 0), "non-finite or non-positive areas"
    assert abs(a.sum() - box[0] * box[1]) <= 1e-8 * box[0] * box[1], f"areas sum to {a.sum()}, box {box}"
    assert np.all(np.isfinite(t.positions)) and np.all(np.isfinite(t.forces()))
    assert math.isfinite(t.energy())
    assert t.n >= MIN_CELLS and len(t.neighbors()) == t.n


def _step_and_check(t, steps, dt, substep):
    check_valid(t)
    before = (t.positions, t.time_steps)
    r = outcome(t.step, steps, dt, substep=substep, max_substeps=64)
    if r is REFUSED and t.growth is None:  # an error leaves the tissue as it was (growth errors keep the last step)
        assert np.array_equal(t.positions, before[0]) and t.time_steps == before[1]
    check_valid(t)


_DIR = Path(tempfile.mkdtemp(prefix="tissue_fuzz_"))


@lru_cache(maxsize=1)
def _blobs():
    return corrupt.valid_saves()



@pytest.fixture(scope="module", autouse=True)
def _compiled():
    """Compile (or load) every kernel before the first example: a cold compile is not a hang."""
    _blobs()  # builds, steps with growth (both samplers) and saves
    t = Tissue.random(16, types=[CellType(), CellType(a0=0.5)], fractions=[0.5, 0.5], seed=0)
    t.step(3, 0.05, substep=True)
    t.neighbors()


# ------------------------------------------------------------------------------------------ positions
@st.composite
def point_sets(draw):
    n = draw(st.integers(MIN_CELLS - 2, 48))
    L = draw(st.sampled_from([1.0, math.sqrt(n), 10.0, 1e-3, 1e4]) | st.floats(0.5, 30.0))
    rng = np.random.default_rng(draw(st.integers(0, 2 ** 32 - 1)))
    kind = draw(st.sampled_from(["uniform", "cluster", "lattice", "collinear", "duplicate", "wrapped", "special"]))
    if kind == "cluster":  # all cells in a small corner or disk
        r = draw(st.sampled_from([1e-9, 1e-6, 1e-3, 0.05, 0.3, 0.6]))
        xy = rng.uniform(0, r * L, (n, 2))
    elif kind == "lattice":  # near-cocircular: a square lattice with tiny jitter
        m = int(math.ceil(math.sqrt(n)))
        g = (np.stack(np.meshgrid(np.arange(m), np.arange(m)), -1).reshape(-1, 2)[:n] + 0.5) * L / m
        xy = g + rng.normal(0, draw(st.sampled_from([0.0, 1e-15, 1e-12, 1e-9, 1e-6, 1e-3])) * L, g.shape)
    elif kind == "collinear":
        xy = np.stack([rng.uniform(0, L, n), np.full(n, 0.5 * L) + rng.normal(0, 1e-12, n)], 1)
    elif kind == "duplicate":
        xy = rng.uniform(0, L, (n, 2))
        i, j = rng.integers(n, size=2)
        xy[i] = xy[j] + draw(st.sampled_from([0.0, 1e-14, 1e-9, 1e-6 * L]))
    elif kind == "wrapped":  # outside the box: wrapped by the constructor
        xy = rng.uniform(0, L, (n, 2)) + rng.integers(-3, 4, (n, 2)) * L * draw(st.sampled_from([1, 10 ** 6]))
    else:
        xy = rng.uniform(0, L, (n, 2))
    if kind == "special":
        v = draw(st.sampled_from([np.nan, np.inf, -np.inf, 1e300, -1e300, 1j, "x", None]))
        xy = xy.astype(complex) if isinstance(v, complex) else (xy.astype(object) if not isinstance(v, float) else xy)
        xy[rng.integers(n), rng.integers(2)] = v
    return xy, L


@examples(40)
@given(ps=point_sets(), v0=st.sampled_from([0.0, 0.05, 0.5]), p0=st.sampled_from([3.3, 3.8, 4.2, 6.0]),
       steps=st.integers(1, 30), dt=st.sampled_from([1e-3, 0.01, 0.05]), substep=st.booleans(),
       seed=st.integers(0, 1000))
def test_fuzz_positions(ps, v0, p0, steps, dt, substep, seed):
    xy, L = ps
    t = outcome(Tissue.from_positions, xy, L, types=[CellType(v0=v0, p0=p0)], seed=seed)
    if t is REFUSED:
        return
    _step_and_check(t, steps, dt, substep)


# ----------------------------------------------------------------------------------------- cell types
EXTREMES = [0.0, -0.0, 1e-300, 1e-12, 1e-3, 0.2, 1.0, 3.8, 5.0, 1e3, 1e6, 1e12, 1e300, -1.0, math.nan, math.inf,
            -math.inf]
values = (st.sampled_from(EXTREMES) | st.floats(-10, 100) | st.integers(-2, 10 ** 6) | st.booleans() | st.none()
          | st.text(max_size=2) | st.complex_numbers(max_magnitude=5) | st.sampled_from([[1.0], {"a": 1}]))
FIELDS = ("a0", "p0", "K", "gamma", "v0", "Dr", "lam", "r0", "beta")


@st.composite
def cell_types(draw):
    chosen = draw(st.sets(st.sampled_from(FIELDS), max_size=4))
    return {f: draw(values) for f in chosen}


@examples(60)
@given(a=cell_types(), b=cell_types(), two=st.booleans(), n=st.integers(MIN_CELLS, 40),
       growth=st.sampled_from([None, "exact", "bernoulli"]), steps=st.integers(1, 20),
       dt=st.sampled_from([1e-4, 1e-3, 0.01, 0.05, 0.2]), substep=st.booleans(), seed=st.integers(0, 1000))
def test_fuzz_cell_types(a, b, two, n, growth, steps, dt, substep, seed):
    types = []
    for kw in ([a, b] if two else [a]):
        ct = outcome(CellType, **kw)
        if ct is REFUSED:
            return
        assert all(math.isfinite(getattr(ct, f)) for f in FIELDS)
        types.append(ct)
    t = outcome(Tissue.random, n, types=types, fractions=[0.5, 0.5] if two else None, seed=seed)
    if t is REFUSED:
        return
    if growth is not None:
        t.growth = Growth(sampler=growth, max_cells=4 * n)
    import warnings

    with warnings.catch_warnings():
        warnings.simplefilter("ignore")  # RateWarning / GuardWarning are advice, not outcomes
        _step_and_check(t, steps, dt, substep)


# ----------------------------------------------------------------------------------------- save files
def _load_and_check(data):
    path = _DIR / "f.npz"
    path.write_bytes(data)
    t = outcome(Tissue.load, path)
    if t is REFUSED:
        return
    why = corrupt.consistent(t)  # areas equal a fresh rebuild's, one step ends valid or with an error
    assert why is None, why


@examples(150)
@given(which=st.integers(0, 2), seed=st.integers(0, 2 ** 32 - 1))
def test_fuzz_save_files_random_corruptions(which, seed):
    data, what = corrupt.mutate(_blobs()[which], np.random.default_rng(seed))
    _load_and_check(data)


@examples(150)
@given(which=st.integers(0, 2), name=st.sampled_from(corrupt.ALL), at=st.integers(0, 10 ** 6),
       ival=st.integers(-2 ** 63, 2 ** 63 - 1) | st.integers(-3, 300), fval=st.floats() | st.floats(-50, 50))
def test_fuzz_save_files_one_value(which, name, at, ival, fval):
    z = np.load(io.BytesIO(_blobs()[which]))
    d = {k: z[k] for k in z.files}
    a = d[name].astype(np.int64 if name in corrupt.INT_ARRAYS else np.float64)
    a.flat[at % a.size] = ival if name in corrupt.INT_ARRAYS else fval
    d[name] = a
    buf = io.BytesIO()
    np.savez(buf, **d)
    _load_and_check(buf.getvalue())


@examples(80)
@given(which=st.integers(0, 2), key=st.sampled_from(["box", "mu", "key", "step", "types", "stats", "version",
                                                     "growth"]),
       value=st.recursive(st.none() | st.booleans() | st.floats() | st.integers() | st.text(max_size=4),
                          lambda c: st.lists(c, max_size=3) | st.dictionaries(st.text(max_size=4), c, max_size=3),
                          max_leaves=6))
def test_fuzz_save_file_meta(which, key, value):
    z = np.load(io.BytesIO(_blobs()[which]))
    d = {k: z[k] for k in z.files}
    meta = json.loads(str(d["meta"]))
    meta[key] = value
    d["meta"] = np.array(json.dumps(meta))
    buf = io.BytesIO()
    np.savez(buf, **d)
    _load_and_check(buf.getvalue())


# ----------------------------------------------------------------------------------------- model files
# what agents.load_sb3 reads: a model zip, its sidecar final.json and a vecnormalize.pkl beside it (issue 24,
# point 6): each either loads (obs statistics applied wherever there are some) or is refused with a
# ModelFileError naming the file; never another exception (AssertionError, torch's RuntimeError, TypeError,
# JSONDecodeError, a path that becomes nope.zip.zip, statistics that fail later inside torch)
@lru_cache(maxsize=1)
def _model_blobs():
    """(zip bytes, observation size, vecnormalize.pkl bytes) of a tiny PPO on the easy task."""
    sb3 = pytest.importorskip("stable_baselines3")
    from stable_baselines3.common.vec_env import DummyVecEnv, VecNormalize

    from tissue_env.envs.therapy_env import make_registered

    env = make_registered("tissue_env/TherapyEasy-v0")
    model = sb3.PPO("MlpPolicy", env, n_steps=16, batch_size=16, device="cpu", seed=0, policy_kwargs={"net_arch": [4]})
    buf = io.BytesIO()
    model.save(buf)
    vn = VecNormalize(DummyVecEnv([lambda: env]), norm_obs=True, norm_reward=False)
    path = _DIR / "vn.pkl"
    vn.save(str(path))
    return buf.getvalue(), env.observation_space.shape[0], path.read_bytes()


json_values = st.recursive(st.none() | st.booleans() | st.floats() | st.integers(-2, 10 ** 30) | st.text(max_size=6)
                           | st.sampled_from(["PPO", "SAC", "PPO-norm", "__name__", "common", "BaseAlgorithm"]),
                           lambda c: st.lists(c, max_size=3) | st.dictionaries(st.text(max_size=5), c, max_size=3),
                           max_leaves=6)


@st.composite
def obs_norms(draw, dim):
    def arr(good):
        kind = draw(st.sampled_from(["ok", "ok", "short", "nan", "neg", "inf", "junk"]))
        a = [float(draw(st.floats(0.01, 2.0))) if good else float(draw(st.floats(-2, 2))) for _ in range(dim)]
        if kind == "short":
            a = a[:-1]
        elif kind in ("nan", "neg", "inf"):
            a[draw(st.integers(0, dim - 1))] = {"nan": math.nan, "neg": -1.0, "inf": math.inf}[kind]
        elif kind == "junk":
            a = draw(json_values)
        return a
    out = {"mean": arr(False), "var": arr(True)}
    for k in ("epsilon", "clip_obs"):
        if draw(st.booleans()):
            out[k] = draw(st.sampled_from([1e-8, 10.0, 0, -1.0, math.nan, "x", True]))
    if draw(st.integers(0, 5)) == 0:
        out[draw(st.text(max_size=4))] = 1
    return out


@st.composite
def model_dirs(draw):
    blob, dim, pkl = _model_blobs()
    d = Path(tempfile.mkdtemp(dir=_DIR))
    zkind = draw(st.sampled_from(["ok", "ok", "ok", "truncate", "flip", "zero", "missing", "dir"]))
    rng = np.random.default_rng(draw(st.integers(0, 2 ** 32 - 1)))
    data = bytearray(blob)
    if zkind == "truncate":
        data = data[: int(rng.integers(0, len(data)))]
    elif zkind == "flip":
        for _ in range(int(rng.integers(1, 8))):
            i = int(rng.integers(len(data)))
            data[i] ^= int(rng.integers(1, 256))
    elif zkind == "zero":
        i = int(rng.integers(len(data)))
        data[i: i + int(rng.integers(1, 200))] = bytes(min(len(data) - i, 200))[: len(data[i: i + 200])]
    name = draw(st.sampled_from(["final.zip", "tissue_env-TherapyEasy-v0.zip", "best_model.zip", "m_64_steps.zip"]))
    if zkind != "missing":
        (d / name).write_bytes(bytes(data))
    meta = draw(st.none() | st.fixed_dictionaries({}, optional={
        "algo": st.sampled_from(["PPO", "PPO-norm", "SAC"]) | json_values, "sb3_algo": st.just("PPO") | json_values,
        "label": st.sampled_from(["PPO", "PPO-norm"]) | json_values, "env": json_values,
        "obs_norm": st.none() | obs_norms(dim) | json_values}) | json_values | st.text(max_size=20))
    if meta is not None:
        side = (d / name).with_suffix(".json")
        side.write_text(meta if isinstance(meta, str) else json.dumps(meta))
    where = draw(st.sampled_from([None, None, "beside", "zoo", "checkpoint", "junk"]))
    if where is not None:
        target = {"beside": d / "vecnormalize.pkl", "zoo": d / Path(name).stem / "vecnormalize.pkl",
                  "checkpoint": d / "m_vecnormalize_64_steps.pkl", "junk": d / "vecnormalize.pkl"}[where]
        target.parent.mkdir(exist_ok=True)
        target.write_bytes(pkl if where != "junk" else bytes(rng.integers(0, 256, 64, dtype=np.uint8)))
    path = d if zkind == "dir" else d / draw(st.sampled_from([name, Path(name).stem]))
    return path, meta, where


@examples(30)
@given(case=model_dirs(), algo=st.none() | st.sampled_from(["PPO", "SAC", "__class__", "nope"]))
def test_fuzz_model_files(case, algo):
    from agents import ModelFileError, NormalizedObservations, load_sb3

    path, meta, where = case
    try:
        with budget():
            m = load_sb3(path, algo=algo)
    except ModelFileError as e:
        assert str(path.parent if path.name not in str(e) else path) in str(e) or "vecnormalize" in str(e), str(e)
        event("model file: refused (ModelFileError)")
        return
    except ValueError as e:   # the algo argument itself (not the file)
        assert algo is not None and str(e).startswith(f"algo = {algo!r} is invalid"), str(e)
        event("model file: refused (algo argument)")
        return
    event("model file: loaded")
    assert hasattr(m, "predict")
    norm = isinstance(meta, dict) and any(isinstance(meta.get(k), str) and meta[k].endswith("-norm")
                                          for k in ("algo", "label", "sb3_algo"))
    findable = where in ("beside", "zoo") or (where == "checkpoint" and path.name.startswith("m_64"))
    has_stats = (isinstance(meta, dict) and meta.get("obs_norm") is not None) or findable
    assert not norm or has_stats   # a '-norm' model never loads without statistics
    if isinstance(meta, dict) and meta.get("obs_norm") is not None:
        assert isinstance(m, NormalizedObservations)   # the sidecar's statistics are applied, never dropped
    if isinstance(m, NormalizedObservations):
        obs = np.zeros(m.observation_space.shape, np.float32)
        a, _ = m.predict(obs)
        assert np.all(np.isfinite(a))


# ------------------------------------------------ offline models, datasets and resume files (issue 33)
_OFFLINE_TASK = "tissue_env/TherapyToxicity-v0"
json_values = st.recursive(
    st.none() | st.booleans() | st.integers(-10 ** 20, 10 ** 20) | st.floats(allow_nan=True, allow_infinity=True)
    | st.text(max_size=20),
    lambda inner: st.lists(inner, max_size=16) | st.dictionaries(st.text(max_size=8), inner, max_size=6),
    max_leaves=30)


@lru_cache(maxsize=1)
def _offline_model():
    """A bc model folder as studies.offline.train writes it (random weights, real observation statistics),
    and some observations."""
    import gymnasium as gym
    import torch

    from tissue_env.offline.grid import DoseGrid
    from tissue_env.offline.learners import build, policy_net

    env = gym.make(_OFFLINE_TASK)
    obs = np.stack([env.reset(seed=s)[0] for s in range(4)])
    grid = DoseGrid(env.unwrapped.config)
    torch.manual_seed(0)
    net = policy_net("bc", build("bc", obs.shape[1], grid.n, grid.k, 16))
    d = _DIR / "offline_model"
    d.mkdir(exist_ok=True)
    torch.save(net.state_dict(), d / "policy.pt")
    std = obs.std(0)
    meta = {"task_id": _OFFLINE_TASK, "learner": "bc", "behaviour": "random", "dataset_id": "x",
            "obs_mean": obs.mean(0).tolist(), "obs_std": np.where(std > 1e-6, std, 1.0).tolist(),
            "obs_dim": obs.shape[1], "n_actions": grid.n, "k": grid.k, "grid_levels": grid.n_levels, "hidden": 16}
    return d, meta, obs, env.action_space


def _offline_outcome(folder, broken):
    """Load the folder: ModelFileError naming ``broken``, or an agent whose actions are in the action space."""
    import agents

    _, _, obs, space = _offline_model()
    try:
        with budget():
            agent = agents.load_offline(folder)
    except agents.ModelFileError as e:
        assert str(broken) in str(e), str(e)
        event("offline model: refused naming the file")
        return
    acts, _ = agent.predict(obs)
    assert all(space.contains(a) for a in acts)
    event("offline model: loaded, actions in the space")


@examples(60)
@given(key=st.sampled_from(["task_id", "learner", "behaviour", "dataset_id", "obs_mean", "obs_std", "obs_dim",
                            "n_actions", "k", "grid_levels", "hidden"]),
       value=json_values | st.lists(st.floats(allow_nan=True, allow_infinity=True), min_size=13, max_size=15))
def test_fuzz_offline_final_json(key, value):
    import shutil

    d, meta, _, _ = _offline_model()
    f = _DIR / "offline_fuzz_meta"
    shutil.rmtree(f, ignore_errors=True)
    shutil.copytree(d, f)
    (f / "final.json").write_text(json.dumps(dict(meta, **{key: value})))
    _offline_outcome(f, f / "final.json")


@examples(60)
@given(at=st.floats(0, 1), length=st.integers(0, 64), byte=st.integers(0, 255), cut=st.booleans())
def test_fuzz_offline_policy_bytes(at, length, byte, cut):
    import shutil

    d, meta, _, _ = _offline_model()
    f = _DIR / "offline_fuzz_pt"
    shutil.rmtree(f, ignore_errors=True)
    shutil.copytree(d, f)
    (f / "final.json").write_text(json.dumps(meta))
    raw = (d / "policy.pt").read_bytes()
    i = int(at * (len(raw) - 1))
    raw = raw[:i] if cut else raw[:i] + bytes([byte]) * length + raw[i + length:]
    (f / "policy.pt").write_bytes(raw)
    _offline_outcome(f, f / "policy.pt")


@lru_cache(maxsize=1)
def _dataset():
    from studies.offline.datasets import clinic
    from tissue_env.offline import data

    root = _DIR / "dataset"
    eps = data.generate("toxicity", clinic("toxicity", "random"), episodes=2, workers=1, progress=False)
    data.write_dataset(eps, "toxicity", "random", root)
    return root


@examples(40)
@given(which=st.sampled_from(["data/main_data.hdf5", "data/metadata.json", "checksums.json"]), at=st.floats(0, 1),
       length=st.integers(0, 32), byte=st.integers(0, 255), cut=st.booleans())
def test_fuzz_datasets(which, at, length, byte, cut):
    """A dataset with a byte range overwritten or cut is refused naming the file, or is byte-identical."""
    pytest.importorskip("minari")
    import shutil

    from tissue_env.offline import data

    root = _dataset()
    d = _DIR / "dataset_fuzz"
    shutil.rmtree(d, ignore_errors=True)
    shutil.copytree(root, d)
    p = d / "tissue_env/toxicity/random-v0" / which
    raw = p.read_bytes()
    i = int(at * (len(raw) - 1))
    new = raw[:i] if cut else raw[:i] + bytes([byte]) * length + raw[i + length:]
    p.write_bytes(new)
    try:
        with budget():
            data.load("toxicity", "random", d).total_episodes   # noqa: B018
    except data.DatasetFileError as e:
        named = p if which != "checksums.json" else p.parent
        assert str(named) in str(e) or (which == "checksums.json" and "checksums.json" in str(e)), str(e)
        event("dataset: refused naming the file")
        return
    assert new == raw or which == "checksums.json" and json.loads(new) == json.loads(raw)
    event("dataset: unchanged, loaded")


@examples(60)
@given(value=json_values, cut=st.integers(0, 200))
def test_fuzz_zoo_progress(value, cut):
    """A zoo run's progress.json, random or a valid one cut short: the run resumes from a valid curve or
    starts again (a warning), never an exception."""
    import shutil
    import warnings

    from tissue_env.training.zoo_run import ZooRun, _curve_ok

    out = _DIR / "zoo_fuzz"
    shutil.rmtree(out, ignore_errors=True)
    (out / "checkpoints").mkdir(parents=True)
    (out / "checkpoints" / "m_100.zip").write_bytes(b"x")
    good = json.dumps({"curve": [{"steps": 100, "mean": -1.0, "lo": -2.0, "hi": 0.0}], "wall_s": 3.0,
                       "resumes": []})
    (out / "progress.json").write_text(json.dumps(value) if cut > 100 else good[:cut])
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        run = ZooRun(out, None, _OFFLINE_TASK, [0], False)
    assert _curve_ok(run.curve) and math.isfinite(run.wall) or run.curve == []
    event("zoo progress: resumed" if run.curve else "zoo progress: starts again")


@examples(60)
@given(value=json_values | st.fixed_dictionaries({"value": json_values, "hyper": json_values,
                                                  "curve": json_values, "wall_s": json_values}),
       cut=st.integers(0, 200))
def test_fuzz_tune_baseline(value, cut):
    """A tune baseline.json, random or a valid one cut short: used when it is a baseline, else trained again
    with a BaselineWarning naming the file."""
    import warnings

    pytest.importorskip("optuna")
    from tissue_env.training import tune

    p = _DIR / "baseline.json"
    good = json.dumps({"value": -1.5, "hyper": {}, "curve": [], "wall_s": 1.0})
    p.write_text(json.dumps(value) if cut > 100 else good[:cut])
    with warnings.catch_warnings(record=True) as w:
        warnings.simplefilter("always")
        got = tune._read_baseline(p)
    if got is None:
        assert any(issubclass(x.category, tune.BaselineWarning) and str(p) in str(x.message) for x in w)
        event("tune baseline: trained again")
    else:
        assert math.isfinite(got["value"])
        event("tune baseline: used")
