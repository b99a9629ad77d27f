"""Issue 33 (hardening, third round): atomic saves, seeds checked before any lane works, model folders that
cannot run code, broken offline models and datasets refused naming the file, and folders one process at a time."""
import json
import threading

import numpy as np
import pytest

from tissue_env.sim import CellType, Tissue


class Killed(BaseException):
    """A process killed in the middle of a write (raised by a patched writer after part of the bytes)."""


# ------------------------------------------------------------------ point 4: Tissue.save is atomic
def test_a_save_killed_midway_leaves_the_previous_save_whole(tmp_path, monkeypatch):
    t = Tissue.random(30, types=[CellType()], fractions=[1.0], seed=1)
    p = tmp_path / "t.npz"
    t.save(p)
    before = t.positions.copy()
    t.step(20)
    real = np.savez

    def dies(fh, **arrays):   # writes the first bytes of the new file, then the process is gone
        fh.write(b"PK\x03\x04 partial")
        raise Killed

    monkeypatch.setattr(np, "savez", dies)
    with pytest.raises(Killed):
        t.save(p)
    monkeypatch.setattr(np, "savez", real)
    np.testing.assert_array_equal(Tissue.load(p).positions, before)   # the old state, whole
    assert sorted(x.name for x in tmp_path.iterdir()) == ["t.npz"]   # no temporary left behind
    t.save(p)
    assert np.array_equal(Tissue.load(p).positions, t.positions)


# ------------------------------------------------------------------ point 5: seeds
BAD_SEEDS = [-1, np.arange(3), [0, -1], "ab", 2.5, True, [0.5, 1], np.zeros((2, 1), int), {"a": 1}, [None, "x"]]


@pytest.fixture(scope="module")
def venv():
    from tissue_env.envs.vector_env import TherapyVectorEnv

    v = TherapyVectorEnv(2, preset="tissue_env/TherapyEasy-v0", backend="threads")
    yield v
    v.close()


@pytest.mark.parametrize("seed", BAD_SEEDS, ids=repr)
def test_a_bad_seed_is_refused_naming_it_and_the_vector_env_stays_usable(venv, seed):
    with pytest.raises(ValueError, match=r"(?s)seed.* is invalid|seeds for 2 envs") as e:
        venv.reset(seed=seed)
    assert "allowed" in str(e.value)
    obs, _ = venv.reset(seed=np.arange(2))   # numpy integers are seeds
    obs2, _ = venv.reset(seed=0)
    np.testing.assert_array_equal(obs, obs2)
    venv.step(np.full(venv.action_space.shape, 0.1, np.float32))


def test_a_single_env_on_training_patients_refuses_a_negative_seed_in_its_own_words():
    from tissue_env.envs.therapy_env import make_registered

    env = make_registered("tissue_env/TherapyEasy-v0", patients="train")
    for bad in (-1, 2.5, "3"):
        with pytest.raises(ValueError, match=r"reset: seed = .* is invalid; allowed: None or an integer >= 0"):
            env.reset(seed=bad)
    a, _ = env.reset(seed=np.int64(4))
    b, _ = env.reset(seed=4)
    np.testing.assert_array_equal(a, b)


# ------------------------------------------------------------------ the lock (points 2 and 8)
def test_a_second_holder_of_a_folder_is_refused_naming_the_folder(tmp_path):
    from tissue_env._files import FolderLockedError, folder_lock

    with folder_lock(tmp_path / "run", "the zoo run"):
        with pytest.raises(FolderLockedError, match=r"run: the zoo run is in use by another process"):
            with folder_lock(tmp_path / "run", "the zoo run"):
                pass
        err = []
        th = threading.Thread(target=lambda: err.append(_try_lock(tmp_path / "run")))
        th.start()
        th.join()
        assert err == ["refused"]
    with folder_lock(tmp_path / "run"):   # released with the block
        pass


def _try_lock(folder):
    from tissue_env._files import FolderLockedError, folder_lock

    try:
        with folder_lock(folder):
            return "held"
    except FolderLockedError:
        return "refused"


# ------------------------------------------------------------------ points 1 and 6: offline model folders
TASK = "tissue_env/TherapyToxicity-v0"


@pytest.fixture(scope="module")
def offline_model(tmp_path_factory):
    """A bc model folder as studies.offline.train writes it (weights drawn at random, the statistics of real
    observations), and the doses it gives on a few observations."""
    import gymnasium as gym
    import torch

    import agents
    from tissue_env.offline.grid import DoseGrid
    from tissue_env.offline.learners import build, policy_net

    env = gym.make(TASK)
    obs = np.stack([env.reset(seed=s)[0] for s in range(6)])
    grid = DoseGrid(env.unwrapped.config)
    torch.manual_seed(0)
    net = policy_net("bc", build("bc", obs.shape[1], grid.n, grid.k, 16))
    d = tmp_path_factory.mktemp("offline") / "bc-random"
    d.mkdir()
    torch.save(net.state_dict(), d / "policy.pt")
    std = obs.std(0)
    meta = {"schema": "tissue_env.offline_model/1", "task_id": TASK, "learner": "bc", "behaviour": "random",
            "dataset_id": "tissue_env/toxicity/random-v0", "obs_mean": obs.mean(0).tolist(),
            "obs_std": np.where(std > 1e-6, std, 1.0).tolist(), "obs_dim": obs.shape[1], "n_actions": grid.n,
            "k": grid.k, "grid_levels": grid.n_levels, "hidden": 16}
    (d / "final.json").write_text(json.dumps(meta))
    doses = agents.load_offline(d).predict(obs)[0]
    assert len(np.unique(doses)) > 1   # the statistics matter for these observations
    return d, meta, obs, doses


def test_a_model_folder_naming_a_module_runs_no_code(offline_model, tmp_path, monkeypatch):
    """final.json's task_id 'evil_mod:X-v0' would make gym.make import evil_mod.py from the working directory."""
    import agents

    d, meta, _, _ = offline_model
    bad = tmp_path / "model"
    bad.mkdir()
    (bad / "policy.pt").write_bytes((d / "policy.pt").read_bytes())
    marker = tmp_path / "ran"
    (tmp_path / "evil_mod.py").write_text(f"open({str(marker)!r}, 'w').write('x')\n")
    monkeypatch.chdir(tmp_path)
    monkeypatch.syspath_prepend(str(tmp_path))
    for tid in ("evil_mod:X-v0", "evil_mod:tissue_env/TherapyToxicity-v0", "CartPole-v1", ["x"]):
        (bad / "final.json").write_text(json.dumps(dict(meta, task_id=tid)))
        with pytest.raises(agents.ModelFileError, match=r"final\.json: task_id = .* is invalid; allowed: a "
                                                        r"registered id of tissue_env"):
            agents.load_offline(bad)
        assert not marker.exists()


def _broken_models(meta):
    """(name, final.json object or text, policy.pt bytes transform): the attacks on one model folder."""
    import torch

    dim = meta["obs_dim"]
    m, s = meta["obs_mean"], meta["obs_std"]

    def sd_edit(f):
        def edit(raw):
            import io

            sd = torch.load(io.BytesIO(raw), weights_only=True)
            f(sd)
            buf = io.BytesIO()
            torch.save(sd, buf)
            return buf.getvalue()
        return edit

    first = "0.weight"
    meta_cases = {
        "std zero": dict(meta, obs_std=[0.0] + s[1:]), "std negative": dict(meta, obs_std=[-s[0]] + s[1:]),
        "std huge": dict(meta, obs_std=[1e30] + s[1:]), "std inf": dict(meta, obs_std=[1e400] + s[1:]),
        "std nan": dict(meta, obs_std=[float("nan")] + s[1:]), "mean nan": dict(meta, obs_mean=[float("nan")] + m[1:]),
        "mean inf": dict(meta, obs_mean=[-1e400] + m[1:]), "mean huge": dict(meta, obs_mean=[1e30] + m[1:]),
        "mean one entry": dict(meta, obs_mean=m[:1]), "std one entry": dict(meta, obs_std=s[:1]),
        "mean short": dict(meta, obs_mean=m[:-1]), "std long": dict(meta, obs_std=s + [1.0]),
        "mean scalar": dict(meta, obs_mean=1.0), "std string": dict(meta, obs_std="1"),
        "mean strings": dict(meta, obs_mean=[str(x) for x in m]), "mean bools": dict(meta, obs_mean=[True] * dim),
        "mean nested": dict(meta, obs_mean=[[x] for x in m]), "std null": dict(meta, obs_std=None),
        "mean dict": dict(meta, obs_mean={"a": 1}),
        "task module": dict(meta, task_id="os:X-v0"), "task other": dict(meta, task_id="CartPole-v1"),
        "task int": dict(meta, task_id=3), "task unknown": dict(meta, task_id="tissue_env/Nope-v0"),
        "learner unknown": dict(meta, learner="xgb"), "learner list": dict(meta, learner=["bc"]),
        "hidden zero": dict(meta, hidden=0), "hidden huge": dict(meta, hidden=10 ** 9),
        "hidden float": dict(meta, hidden=16.5), "hidden string": dict(meta, hidden="16"),
        "hidden other": dict(meta, hidden=32), "obs_dim other": dict(meta, obs_dim=dim + 1),
        "obs_dim negative": dict(meta, obs_dim=-1), "obs_dim huge": dict(meta, obs_dim=10 ** 12),
        "n_actions other": dict(meta, n_actions=meta["n_actions"] + 1), "n_actions zero": dict(meta, n_actions=0),
        "k zero": dict(meta, k=0), "k two": dict(meta, k=2), "grid one": dict(meta, grid_levels=1),
        "grid huge": dict(meta, grid_levels=10 ** 6), "grid float": dict(meta, grid_levels=6.0),
        "grid bool": dict(meta, grid_levels=True), "behaviour int": dict(meta, behaviour=1),
        "missing key": {k: v for k, v in meta.items() if k != "obs_std"},
    }
    cases = [(k, v, None) for k, v in meta_cases.items()]
    cases += [("json list", [meta], None), ("json text", "not json", None), ("json truncated", json.dumps(meta)[:40],
              None), ("json empty", "", None), ("json null", "null", None), ("json bytes", b"\xff\xfe\x00", None)]

    def nan_first(sd):
        sd[first][0, 0] = float("nan")

    def int_weights(sd):
        sd[first] = sd[first].round().to(torch.int64)

    def drop(sd):
        del sd[first]

    def extra(sd):
        sd["x"] = torch.zeros(1)

    def reshape(sd):
        sd[first] = sd[first][:, :-1]

    def inf_bias(sd):
        sd["0.bias"][0] = float("inf")

    cases += [("weights nan", meta, sd_edit(nan_first)), ("weights int", meta, sd_edit(int_weights)),
              ("weights missing", meta, sd_edit(drop)), ("weights extra", meta, sd_edit(extra)),
              ("weights shape", meta, sd_edit(reshape)), ("bias inf", meta, sd_edit(inf_bias)),
              ("pt truncated", meta, lambda raw: raw[:len(raw) // 2]), ("pt empty", meta, lambda raw: b""),
              ("pt garbage", meta, lambda raw: b"\x80\x04garbage"), ("pt tensor", meta, _one_tensor),
              ("pt pickle code", meta, _pickle_payload), ("pt missing", meta, lambda raw: None)]
    return cases


def _one_tensor(raw):
    import io

    import torch

    buf = io.BytesIO()
    torch.save(torch.zeros(3), buf)
    return buf.getvalue()


def _pickle_payload(raw):
    import pickle

    class P:
        def __reduce__(self):
            return (eval, ("open('pt_ran', 'w')",))

    return pickle.dumps(P())


def attack_offline_models(d, meta, obs, doses, tmp_path):
    """Every broken folder of :func:`_broken_models`: ``refused`` (ModelFileError naming the broken file),
    ``clean`` (loads and gives the intact model's doses) or ``bad`` (anything else)."""
    import agents

    out = {}
    for i, (name, m, pt) in enumerate(_broken_models(meta)):
        f = tmp_path / f"m{i}"
        f.mkdir()
        raw = (d / "policy.pt").read_bytes()
        raw = pt(raw) if pt is not None else raw
        if raw is not None:
            (f / "policy.pt").write_bytes(raw)
        if isinstance(m, bytes):
            (f / "final.json").write_bytes(m)
        else:
            (f / "final.json").write_text(m if isinstance(m, str) else json.dumps(m))
        broken = str(f / ("policy.pt" if pt is not None else "final.json"))
        try:
            got = agents.load_offline(f).predict(obs)[0]
        except agents.ModelFileError as e:
            out[name] = "refused" if broken in str(e) else f"bad: names another file: {e}"
        except Exception as e:   # noqa: BLE001  what the attack looks for
            out[name] = f"bad: {type(e).__name__}: {e}"
        else:
            out[name] = "clean" if np.array_equal(got, doses) else f"bad: doses {got.ravel()} for {doses.ravel()}"
    return out


def test_broken_offline_model_folders_are_refused_naming_the_file(offline_model, tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)
    res = attack_offline_models(*offline_model, tmp_path)
    bad = {k: v for k, v in res.items() if v not in ("refused", "clean")}
    assert not bad
    assert len(res) >= 59 and sum(v == "refused" for v in res.values()) >= 58
    assert not (tmp_path / "pt_ran").exists()


# ------------------------------------------------------------------ point 6: Minari datasets checked on load
@pytest.fixture(scope="module")
def dataset(tmp_path_factory):
    """A two-episode toxicity dataset as tissue_env.offline.data writes it, and its transitions."""
    pytest.importorskip("minari")
    pytest.importorskip("h5py")
    from studies.offline.datasets import clinic
    from tissue_env.offline import data

    root = tmp_path_factory.mktemp("datasets") / "intact"
    eps = data.generate("toxicity", clinic("toxicity", "random"), episodes=2, workers=1, progress=False)
    data.write_dataset(eps, "toxicity", "random", root)
    return root, _transitions(data.load("toxicity", "random", root))


def _transitions(ds):
    import gymnasium as gym

    from tissue_env.offline import data
    from tissue_env.offline.grid import DoseGrid

    env = gym.make(TASK, fidelity=data.FIDELITY)
    tr = data.transitions(ds, DoseGrid(env.unwrapped.config))
    env.close()
    return tr


def _broken_datasets(root, flips=25, seed=0):
    """(name, edit of a copied dataset folder -> the path the refusal must name): the attacks on a dataset."""
    from tissue_env.offline import data

    base = "tissue_env/toxicity/random-v0"
    h5, md, ck = f"{base}/data/main_data.hdf5", f"{base}/data/metadata.json", f"{base}/{data.CHECKSUMS}"
    size = (root / h5).stat().st_size
    rng = np.random.default_rng(seed)

    def raw(rel, f):
        def edit(d):
            p = d / rel
            b = p.read_bytes()
            p.write_bytes(f(b))
            return p
        return edit

    def flip(at, bit):
        return raw(h5, lambda b: b[:at] + bytes([b[at] ^ (1 << bit)]) + b[at + 1:])

    def meta(f):
        def edit(d):
            p = d / md
            m = json.loads(p.read_text())
            f(m)
            p.write_text(json.dumps(m))
            return p
        return edit

    def remove(rel, named=None):
        def edit(d):
            (d / rel).unlink()
            return d / (named or rel)
        return edit

    def add(d):
        (d / base / "data" / "extra.bin").write_bytes(b"x")
        return d / base / "data" / "extra.bin"

    cases = [("hdf5 half", raw(h5, lambda b: b[:len(b) // 2])), ("hdf5 one byte short", raw(h5, lambda b: b[:-1])),
             ("hdf5 empty", raw(h5, lambda b: b"")), ("hdf5 one byte more", raw(h5, lambda b: b + b"\0")),
             ("hdf5 zeroed block", raw(h5, lambda b: b[:size // 2] + bytes(4096) + b[size // 2 + 4096:])),
             ("hdf5 garbage", raw(h5, lambda b: b"\x89HDF\r\n\x1a\n" + bytes(range(256)) * 4)),
             ("hdf5 missing", remove(h5)), ("metadata missing", remove(md)),
             ("metadata truncated", raw(md, lambda b: b[: len(b) // 2])), ("metadata empty", raw(md, lambda b: b"")),
             ("metadata not utf-8", raw(md, lambda b: b"\xff\xfe" + b)),
             ("metadata list", raw(md, lambda b: b"[" + b + b"]")),
             ("metadata episodes", meta(lambda m: m.update(total_episodes=5))),
             ("metadata steps", meta(lambda m: m.update(total_steps=-1))),
             ("metadata no obs space", meta(lambda m: m.pop("observation_space"))),
             ("metadata obs space", meta(lambda m: m.update(observation_space='{"type": "Box", "dtype": "float32", '
                                                                                  '"shape": [3], "low": [0, 0, 0], '
                                                                                  '"high": [1, 1, 1]}'))),
             ("metadata format", meta(lambda m: m.update(data_format="arrow"))),
             ("metadata no format", meta(lambda m: m.pop("data_format"))),
             ("metadata env spec module", meta(lambda m: m.update(env_spec=m["env_spec"].replace(
                 "tissue_env.envs.therapy_env:make_registered", "evil_mod:make")))),
             ("metadata version", meta(lambda m: m.update(minari_version="99"))),
             ("extra file", add),
             ("checksums missing", remove(ck, named=base)), ("checksums corrupt", raw(ck, lambda b: b[:10])),
             ("checksums list", raw(ck, lambda b: b"[]")),
             ("checksums wrong", raw(ck, lambda b: b.replace(b'"sha256": "', b'"sha256": "0', 1)))]
    for i in range(flips):
        at, bit = int(rng.integers(size)), int(rng.integers(8))
        cases.append((f"hdf5 bit flip {i} (byte {at}, bit {bit})", flip(at, bit)))
    return cases


def attack_datasets(root, intact, tmp_path, flips=25, seed=0, manifest=False):
    """Every broken dataset of :func:`_broken_datasets`, each in a copy of ``root``: ``refused``
    (DatasetFileError naming the broken file), ``clean`` (loads with the intact transitions) or ``bad``.
    With ``manifest``, the dataset's checksums.json is removed and the checksums come from a manifest entry."""
    import shutil

    from tissue_env.offline import data

    out = {}
    entry = {"files": data._file_records("toxicity", "random", root)}
    for i, (name, edit) in enumerate(_broken_datasets(root, flips, seed)):
        if manifest and name.startswith("checksums"):
            continue
        d = tmp_path / f"d{i}"
        shutil.copytree(root, d)
        if manifest:
            (d / "tissue_env/toxicity/random-v0" / data.CHECKSUMS).unlink()
        named = str(edit(d))
        try:
            got = _transitions(data.load("toxicity", "random", d, manifest=entry if manifest else None))
        except data.DatasetFileError as e:
            out[name] = "refused" if named in str(e) else f"bad: names another file: {e}"
        except Exception as e:   # noqa: BLE001  what the attack looks for
            out[name] = f"bad: {type(e).__name__}: {str(e)[:200]}"
        else:
            same = all(np.array_equal(got[k], intact[k], equal_nan=True) for k in intact)
            out[name] = "clean" if same else "bad: loaded with other transitions"
        shutil.rmtree(d)
    return out


def test_an_intact_dataset_loads_against_its_checksums_or_the_manifest(dataset, tmp_path):
    import shutil

    from tissue_env.offline import data

    root, intact = dataset
    assert [p.name for p in data.verify("toxicity", "random", root)] == ["main_data.hdf5", "metadata.json"]
    d = tmp_path / "copy"
    shutil.copytree(root, d)
    (d / "tissue_env/toxicity/random-v0" / data.CHECKSUMS).unlink()
    with pytest.raises(data.DatasetFileError, match="no checksums to check it against"):
        data.load("toxicity", "random", d)
    man = tmp_path / "manifest.json"
    data.write_manifest([{"dataset_id": data.dataset_id("toxicity", "random"),
                          "files": data._file_records("toxicity", "random", d)}], man)
    got = _transitions(data.load("toxicity", "random", d, manifest=man))
    assert all(np.array_equal(got[k], intact[k], equal_nan=True) for k in intact)
    assert data.load("toxicity", "random", d, verify_files=False).total_episodes == 2


def test_broken_datasets_are_refused_naming_the_file(dataset, tmp_path):
    """Before: 14 of 42 broken datasets gave raw h5py / json / KeyError / AssertionError naming no file, and
    1 of 25 bit flips changed observations silently (the checksums were written, never read)."""
    root, intact = dataset
    res = attack_datasets(root, intact, tmp_path)
    bad = {k: v for k, v in res.items() if v != "refused"}
    assert not bad, bad
    assert len(res) == 50
    res = attack_datasets(root, intact, tmp_path / "m", flips=5, manifest=True)
    bad = {k: v for k, v in res.items() if v != "refused"}
    assert not bad, bad


# ------------------------------------------------------------------ point 7: train_offline reruns
def _train_offline(root, models, capsys, *more):
    from studies.offline import train as offline_train

    offline_train.main(["--root", str(root), "--models", str(models), "--manifest", str(models / "none.json"),
                        "--tasks", "toxicity", "--behaviours", "random", "--learners", "bc", "--steps", "5",
                        "--hidden", "16", "--workers", "1", *more])
    return capsys.readouterr().out


def test_train_offline_reruns_after_a_truncated_final_json_or_policy(dataset, tmp_path, capsys, monkeypatch):
    """Before: a truncated final.json crashed every rerun (JSONDecodeError), and a truncated policy.pt beside an
    intact final.json was reported "kept" (load_offline then refused it)."""
    import agents

    root, _ = dataset
    models = tmp_path / "m"
    d = models / "toxicity" / "bc-random"
    assert "1 trained" in _train_offline(root, models, capsys)
    assert f"{d}: kept" in _train_offline(root, models, capsys)
    fj, pt = d / "final.json", d / "policy.pt"
    fj.write_text(fj.read_text()[:30])
    out = _train_offline(root, models, capsys)
    assert f"{fj} is unreadable (JSONDecodeError): trained again" in out and "1 trained" in out
    agents.load_offline(d)
    pt.write_bytes(pt.read_bytes()[:100])
    out = _train_offline(root, models, capsys)
    assert "is not the one" in out and "1 trained" in out and "kept" not in out
    agents.load_offline(d)
    meta = json.loads(fj.read_text())   # a final.json of before policy_sha256: the folder is loaded to judge
    meta.pop("policy_sha256")
    fj.write_text(json.dumps(meta))
    pt.write_bytes(pt.read_bytes()[:100])
    out = _train_offline(root, models, capsys)
    assert "policy.pt: cannot be read" in out and "1 trained" in out
    agents.load_offline(d)

    # a kill in the middle of writing policy.pt leaves the model there before it whole
    import torch

    good = pt.read_bytes()
    real = torch.save

    def killed(obj, f, *a, **k):
        real(obj, f, *a, **k)
        with open(f, "r+b") as fh:
            fh.truncate(50)
        raise Killed

    monkeypatch.setattr(torch, "save", killed)
    with pytest.raises(Killed):
        _train_offline(root, models, capsys, "--force")
    monkeypatch.setattr(torch, "save", real)
    assert pt.read_bytes() == good and f"{d}: kept" in _train_offline(root, models, capsys)


# ------------------------------------------------------------------ point 8: the search, once per folder
@pytest.fixture
def fake_search(monkeypatch):
    """tune with its zoo runs replaced by a stand-in (value = 1 + learning_rate; the baseline 0.5) that
    records its calls; ``kill_at`` (a list of trial numbers) makes those runs die like a killed process."""
    pytest.importorskip("optuna")
    from tissue_env.training import tune

    calls = {"trials": [], "baseline": 0, "kill_at": []}

    def train(task, family, budget, folder, hyper, seed):
        folder.mkdir(parents=True, exist_ok=True)   # as the zoo run does
        if hyper is None:
            calls["baseline"] += 1
            return 0.5, {"curve": [{"mean": 0.5}], "wall_s": 0.0}
        calls["trials"].append(seed)
        if seed in calls["kill_at"]:
            raise Killed
        v = 1.0 + hyper["learning_rate"]
        return v, {"curve": [{"mean": v}], "wall_s": 0.0}

    monkeypatch.setattr(tune, "_train", train)
    return tune, calls


def _tune_args(tmp_path, trials):
    return ["--task", "toxicity", "--family", "PPO", "--budget", "128", "--valid", "2", "--out", str(tmp_path),
            "--trials", str(trials)]


def test_a_second_search_on_the_same_folder_is_refused(fake_search, tmp_path):
    """Before: two tune processes on one --out each ran --trials trials and both trained the baseline."""
    from tissue_env._files import FolderLockedError, folder_lock

    tune, calls = fake_search
    with folder_lock(tmp_path / "toxicity-PPO.lock", "a search"):   # the first process, mid-search
        with pytest.raises(FolderLockedError, match=r"toxicity-PPO\.lock: the search toxicity-PPO .* is in use "
                                                    r"by another process"):
            tune.main(_tune_args(tmp_path, 2))
    assert calls == {"trials": [], "baseline": 0, "kill_at": []}
    tune.main(_tune_args(tmp_path, 1))
    tune.main(_tune_args(tmp_path / "other", 1))   # another folder is another search
    assert calls["trials"] == [0, 0] and calls["baseline"] == 2


def test_the_baseline_is_trained_once_and_a_truncated_one_again_with_a_warning(fake_search, tmp_path):
    """Before: a truncated baseline.json crashed every rerun (JSONDecodeError)."""
    tune, calls = fake_search
    first = tune.main(_tune_args(tmp_path, 1))
    tune.main(_tune_args(tmp_path, 2))
    assert calls["baseline"] == 1 and calls["trials"] == [0, 1]
    done = tmp_path / "trials" / "toxicity-PPO-baseline" / "baseline.json"
    for broken in (done.read_text()[:20], "[]", json.dumps({"value": float("nan"), "hyper": {}, "curve": [],
                                                             "wall_s": 0})):
        done.write_text(broken)
        with pytest.warns(tune.BaselineWarning, match=rf"{done}: is|{done} is .*: the baseline is trained again"):
            again = tune.main(_tune_args(tmp_path, 2))
        assert again["baseline"] == first["baseline"] and json.loads(done.read_text())["value"] == 0.5
    assert calls["baseline"] == 4 and calls["trials"] == [0, 1]


def test_a_killed_trial_is_trained_again_once_even_when_resumed_at_once(fake_search, tmp_path):
    """Before: a trial killed and resumed within the heartbeat's grace (180 s) stayed RUNNING and was never
    retried: the resumed search drew new parameters instead."""
    import optuna

    tune, calls = fake_search
    calls["kill_at"] = [1]
    with pytest.raises(Killed):
        tune.main(_tune_args(tmp_path, 3))
    study = optuna.load_study(study_name="toxicity-PPO", storage=tune.storage(tmp_path / "toxicity-PPO.db"))
    killed = study.trials[1]
    assert killed.state == optuna.trial.TrialState.RUNNING   # as a killed process leaves it
    calls["kill_at"] = [2]   # the retry (trial 2) is killed too: it is not retried a second time
    with pytest.raises(Killed):
        tune.main(_tune_args(tmp_path, 3))
    study = optuna.load_study(study_name="toxicity-PPO", storage=tune.storage(tmp_path / "toxicity-PPO.db"))
    assert study.trials[1].state == optuna.trial.TrialState.FAIL and study.trials[2].params == killed.params
    calls["kill_at"] = []
    out = tune.main(_tune_args(tmp_path, 3))
    study = optuna.load_study(study_name="toxicity-PPO", storage=tune.storage(tmp_path / "toxicity-PPO.db"))
    states = [t.state.name for t in study.trials]
    assert states == ["COMPLETE", "FAIL", "FAIL", "COMPLETE", "COMPLETE"], states
    assert [t["number"] for t in out["trials"]] == [0, 3, 4]
    assert study.trials[3].params != killed.params   # restarted once: trial 3 is a new draw
    assert calls["trials"] == [0, 1, 2, 3, 4] and calls["baseline"] == 1


def test_a_fork_pools_workers_end_with_their_parent(tmp_path):
    """tissue_env._workers.fork_pool, the pool of the offline datasets and studies: a parent killed by SIGKILL
    leaves no worker behind (each has the kernel's parent-death signal and a watchdog)."""
    import os
    import signal
    import subprocess
    import sys
    import time

    pids = tmp_path / "pids"
    code = (
        "import os, time\n"
        "from tissue_env._workers import fork_pool\n"
        "def work(_):\n"
        "    time.sleep(60)\n"
        "with fork_pool(2) as pool:\n"
        "    r = pool.map_async(work, range(2))\n"
        f"    time.sleep(1.0)\n"
        f"    open({str(pids)!r}, 'w').write(' '.join(str(p.pid) for p in pool._pool))\n"
        "    r.get()\n")
    proc = subprocess.Popen([sys.executable, "-c", code])
    for _ in range(200):
        if pids.exists() and pids.read_text():
            break
        time.sleep(0.1)
    workers = [int(p) for p in pids.read_text().split()]
    assert len(workers) == 2
    os.kill(proc.pid, signal.SIGKILL)
    proc.wait()
    deadline = time.time() + 10
    alive = workers
    while alive and time.time() < deadline:
        alive = [p for p in alive if _alive(p)]
        time.sleep(0.1)
    assert not alive, f"workers {alive} outlived their parent"
    with pytest.raises(ValueError, match="workers = 0 is invalid"):
        from tissue_env._workers import fork_pool

        fork_pool(0)


def _alive(pid):
    import os

    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    try:   # a zombie (exited, not yet reaped by init) counts as gone
        with open(f"/proc/{pid}/stat") as fh:
            return fh.read().split(")")[-1].split()[0] != "Z"
    except OSError:
        return False
    return True
