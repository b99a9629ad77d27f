"""Broken model files (issue 24, point 6) and VecNormalize statistics beside a model: every broken file is a
ModelFileError (a ValueError) naming the file and what is wrong; a model trained behind VecNormalize acts
through its statistics, wherever RL Zoo or SB3 saved them, and never loads silently without them."""
import io
import json
import shutil
import zipfile

import numpy as np
import pytest
import stable_baselines3  # noqa: F401  ([test] installs it: a broken install fails here, not skips)

from agents import ModelFileError, NormalizedObservations, load_sb3
from tissue_env.envs.therapy_env import make_registered

ENV_ID = "tissue_env/TherapyEasy-v0"


@pytest.fixture(scope="module")
def saved(tmp_path_factory):
    """A small PPO saved as final.zip with its final.json (as the training scripts write them)."""
    import stable_baselines3 as sb3

    d = tmp_path_factory.mktemp("model")
    env = make_registered(ENV_ID)
    model = sb3.PPO("MlpPolicy", env, n_steps=16, batch_size=16, device="cpu", seed=0,
                    policy_kwargs={"net_arch": [8]})
    model.save(d / "final.zip")
    (d / "final.json").write_text(json.dumps({"algo": "PPO", "env": ENV_ID}))
    return d, model, env


def _copy(saved, tmp_path, meta=None, zip_bytes=None):
    d, _, _ = saved
    out = tmp_path / "m"
    out.mkdir()
    (out / "final.zip").write_bytes(zip_bytes if zip_bytes is not None else (d / "final.zip").read_bytes())
    if meta is not None:
        (out / "final.json").write_text(meta if isinstance(meta, str) else json.dumps(meta))
    return out / "final.zip"


def _without(data, member, replace=None):
    zin = zipfile.ZipFile(io.BytesIO(data))
    buf = io.BytesIO()
    with zipfile.ZipFile(buf, "w") as zout:
        for it in zin.infolist():
            if it.filename == member:
                if replace is not None:
                    zout.writestr(it, replace)
            else:
                zout.writestr(it, zin.read(it))
    return buf.getvalue()


def test_a_good_model_loads(saved, tmp_path):
    p = _copy(saved, tmp_path, {"algo": "PPO", "env": ENV_ID})
    m = load_sb3(p, env=ENV_ID)
    assert not isinstance(m, NormalizedObservations)
    assert load_sb3(p.with_suffix("")) is not None   # the name without .zip, as SB3 takes it


BROKEN_ZIPS = {
    "truncated": (lambda b: b[: len(b) // 2], r"not a readable zip archive"),
    "truncated at the end": (lambda b: b[:-30], r"(not a readable zip archive|lacks .*: truncated)"),
    "damaged member": (lambda b: b[:200] + bytes(x ^ 0xFF for x in b[200:260]) + b[260:],
                       r"(damaged|not a readable zip)"),
    "empty": (lambda b: b"", r"not a readable zip archive"),
    "no policy": (lambda b: _without(b, "policy.pth"), r"lacks \['policy\.pth'\]: truncated, or not a zip"),
    "garbage data": (lambda b: _without(b, "data", replace="{not json"), r"SB3 could not load it as PPO"),
    "garbage policy": (lambda b: _without(b, "policy.pth", replace=b"\x00" * 64), r"SB3 could not load it as PPO"),
}


@pytest.mark.parametrize("case", list(BROKEN_ZIPS))
def test_a_broken_zip_is_a_model_file_error_naming_it(saved, tmp_path, case):
    make, msg = BROKEN_ZIPS[case]
    p = _copy(saved, tmp_path, {"algo": "PPO"}, make((saved[0] / "final.zip").read_bytes()))
    with pytest.raises(ModelFileError, match=rf"^{p}: .*{msg}"):
        load_sb3(p)


BROKEN_META = {
    "algo int": ({"algo": 3}, r"final\.json: algo = 3 is invalid; allowed: an algorithm"),
    "algo null": ({"algo": None}, r"final\.json: algo = None is invalid"),
    "algo dunder": ({"algo": "__name__"}, r"final\.json: algo = '__name__' is invalid"),
    "algo module": ({"algo": "common"}, r"final\.json: algo = 'common' is invalid \(not an algorithm class\)"),
    "algo unknown": ({"algo": "NoSuchAlgo"}, r"final\.json: algo = 'NoSuchAlgo' is invalid"),
    "sb3_algo list": ({"algo": "PPO-norm", "sb3_algo": ["PPO"]}, r"final\.json: sb3_algo = \['PPO'\] is invalid"),
    "no algo": ({"env": ENV_ID}, r"final\.json: no 'algo' key \(keys \['env'\]\)"),
    "malformed": ('{"algo": "PPO",', r"final\.json: not valid JSON \(Expecting"),
    "a list": ("[1, 2]", r"final\.json: holds a JSON list"),
    "not utf-8": (b"\xff\xfe\x00garbage", r"final\.json: (cannot be read|not valid JSON)"),
    "negative variance": ({"algo": "PPO", "obs_norm": {"mean": [0.0] * 13, "var": [1.0] * 12 + [-1.0]}},
                          r"obs_norm\.var\[12\] = -1\.0 is invalid; allowed: a finite number >= 0"),
    "nan mean": ({"algo": "PPO", "obs_norm": {"mean": [float("nan")] + [0.0] * 12, "var": [1.0] * 13}},
                 r"obs_norm\.mean\[0\] = nan is invalid"),
    "wrong shape": ({"algo": "PPO", "obs_norm": {"mean": [0.0] * 3, "var": [1.0] * 3}},
                    r"obs_norm\.mean has shape \(3,\); allowed: the model's observation shape \(13,\)"),
    "strings": ({"algo": "PPO", "obs_norm": {"mean": ["a"] * 13, "var": [1.0] * 13}}, r"obs_norm\.mean is invalid"),
    "unknown key": ({"algo": "PPO", "obs_norm": {"mean": [0.0] * 13, "var": [1.0] * 13, "scale": 2}},
                    r"obs_norm: keys .* are invalid"),
    "zero clip": ({"algo": "PPO", "obs_norm": {"mean": [0.0] * 13, "var": [1.0] * 13, "clip_obs": 0}},
                  r"obs_norm\.clip_obs = 0 is invalid; allowed: a finite number > 0"),
    "not a dict": ({"algo": "PPO", "obs_norm": [1, 2]}, r"obs_norm = \[1, 2\] is invalid"),
}


@pytest.mark.parametrize("case", list(BROKEN_META))
def test_a_broken_sidecar_is_a_model_file_error_naming_it(saved, tmp_path, case):
    meta, msg = BROKEN_META[case]
    if isinstance(meta, bytes):
        p = _copy(saved, tmp_path)
        p.with_suffix(".json").write_bytes(meta)
    else:
        p = _copy(saved, tmp_path, meta)
    with pytest.raises(ModelFileError, match=msg) as ei:
        load_sb3(p)
    assert str(p.with_suffix(".json")) in str(ei.value) and isinstance(ei.value, ValueError)


def test_missing_and_misplaced_paths_say_what_they_are(saved, tmp_path):
    p = _copy(saved, tmp_path, {"algo": "PPO"})
    with pytest.raises(ModelFileError, match=rf"^{p.parent} is a directory; allowed: a model \.zip .*\({p} is one\)"):
        load_sb3(p.parent)
    with pytest.raises(ModelFileError, match=rf"^{tmp_path / 'nope'}: no such file") as ei:
        load_sb3(tmp_path / "nope")
    assert "nope.zip" not in str(ei.value)
    p.unlink()   # final.json without its zip
    with pytest.raises(ModelFileError, match=rf"^{p}: no such file"):
        load_sb3(p)
    (tmp_path / "x").mkdir()
    q = _copy(saved, tmp_path / "x")   # a zip without final.json
    unknown = rf"^{q}: the algorithm is unknown: no sidecar .*final\.json and no RL Zoo args\.yml"
    with pytest.raises(ModelFileError, match=unknown):
        load_sb3(q)
    with pytest.raises(ValueError, match=r"^algo = 'Nope' is invalid"):   # the argument, not the file
        load_sb3(q, algo="Nope")


# ------------------------------------------------------------------------------------------ VecNormalize
def _vecnormalize(env_id, seed=0):
    """A VecNormalize with statistics far from (0, 1), as a run's end leaves them."""
    from stable_baselines3.common.vec_env import DummyVecEnv, VecNormalize

    vn = VecNormalize(DummyVecEnv([lambda: make_registered(env_id)]), norm_obs=True, norm_reward=False,
                      clip_obs=5.0)
    rng = np.random.default_rng(seed)
    dim = vn.observation_space.shape[0]
    vn.obs_rms.mean = rng.normal(0.5, 0.3, dim)
    vn.obs_rms.var = rng.uniform(0.001, 0.1, dim)
    return vn


def _observations(n=6):
    env = make_registered(ENV_ID)
    obs = [env.reset(seed=s)[0] for s in range(n)]
    for _ in range(3):
        obs.append(env.step(env.action_space.sample())[0])
    return np.stack(obs)


def test_rl_zoo_layout_vecnormalize_is_applied(saved, tmp_path):
    """RL Zoo: <log>/<env>.zip (and best_model.zip) beside <log>/<env>/vecnormalize.pkl; no sidecar json."""
    d, model, _ = saved
    log = tmp_path / "ppo" / "tissue_env-TherapyEasy-v0_1"
    (log / "tissue_env-TherapyEasy-v0").mkdir(parents=True)
    shutil.copy(d / "final.zip", log / "tissue_env-TherapyEasy-v0.zip")
    shutil.copy(d / "final.zip", log / "best_model.zip")
    vn = _vecnormalize(ENV_ID)
    vn.save(str(log / "tissue_env-TherapyEasy-v0" / "vecnormalize.pkl"))
    obs = _observations()
    theirs, _ = model.predict(vn.normalize_obs(obs), deterministic=True)   # what RL Zoo's enjoy does
    raw, _ = model.predict(obs, deterministic=True)
    assert not np.array_equal(theirs, raw)   # the statistics matter for these observations
    for name in ("tissue_env-TherapyEasy-v0.zip", "best_model.zip"):
        with pytest.raises(ModelFileError, match=r"vecnormalize\.pkl: the VecNormalize statistics .* are a pickle: "
                                                 r"unpickling it runs any code .* only with trust_pickles=True"):
            load_sb3(log / name, algo="PPO", env=ENV_ID)
        agent = load_sb3(log / name, algo="PPO", env=ENV_ID, trust_pickles=True)
        assert isinstance(agent, NormalizedObservations)
        np.testing.assert_array_equal(agent.normalize(obs), vn.normalize_obs(obs))
        mine, _ = agent.predict(obs, deterministic=True)
        np.testing.assert_array_equal(mine, theirs)


def test_vecnormalize_beside_a_final_zip_and_checkpoints_is_applied(saved, tmp_path):
    d, model, _ = saved
    obs = _observations()
    p = _copy(saved, tmp_path, {"algo": "PPO-norm", "sb3_algo": "PPO", "label": "PPO-norm", "obs_norm": None})
    vn = _vecnormalize(ENV_ID, seed=1)
    vn.save(str(p.parent / "vecnormalize.pkl"))
    np.testing.assert_array_equal(load_sb3(p, trust_pickles=True).predict(obs, deterministic=True)[0],
                                  model.predict(vn.normalize_obs(obs), deterministic=True)[0])
    ck = tmp_path / "ck"   # SB3's CheckpointCallback(save_vecnormalize=True): m_<N>_steps.zip, m_vecnormalize_<N>_...
    ck.mkdir()
    shutil.copy(d / "final.zip", ck / "m_128_steps.zip")
    vn.save(str(ck / "m_vecnormalize_128_steps.pkl"))
    _vecnormalize(ENV_ID, seed=2).save(str(ck / "m_vecnormalize_256_steps.pkl"))   # another checkpoint's
    np.testing.assert_array_equal(load_sb3(ck / "m_128_steps.zip", algo="PPO", trust_pickles=True).normalize(obs),
                                  vn.normalize_obs(obs))


def test_a_norm_model_without_statistics_is_refused_and_statistics_must_agree(saved, tmp_path):
    p = _copy(saved, tmp_path, {"algo": "PPO-norm", "sb3_algo": "PPO", "label": "PPO-norm", "obs_norm": None})
    with pytest.raises(ModelFileError, match=r"final\.json: algo = 'PPO-norm' says the model was trained behind "
                                             r"VecNormalize, but no statistics are there"):
        load_sb3(p)
    vn = _vecnormalize(ENV_ID)
    st = {"mean": vn.obs_rms.mean.tolist(), "var": vn.obs_rms.var.tolist(), "epsilon": vn.epsilon,
          "clip_obs": vn.clip_obs}
    p.with_suffix(".json").write_text(json.dumps({"algo": "PPO", "obs_norm": st}))
    vn.save(str(p.parent / "vecnormalize.pkl"))
    assert isinstance(load_sb3(p, trust_pickles=True), NormalizedObservations)   # the same statistics twice: fine
    st["var"][0] *= 2
    p.with_suffix(".json").write_text(json.dumps({"algo": "PPO", "obs_norm": st}))
    with pytest.raises(ModelFileError, match=r"obs_norm and .*vecnormalize\.pkl hold different statistics"):
        load_sb3(p, trust_pickles=True)
    assert isinstance(load_sb3(p), NormalizedObservations)   # untrusted: the sidecar's, the pickle not opened
    (p.parent / "vecnormalize.pkl").write_bytes(b"not a pickle")
    with pytest.raises(ModelFileError, match=r"vecnormalize\.pkl: cannot be read as SB3's VecNormalize"):
        load_sb3(p, trust_pickles=True)
    with pytest.raises(ModelFileError, match=r"vecnormalize = '.*nope\.pkl': no such file"):
        load_sb3(p, vecnormalize=tmp_path / "nope.pkl")


class _Payload:
    def __init__(self, marker):
        self.marker = marker

    def __reduce__(self):
        return (open, (self.marker, "w"))


def test_a_pickle_beside_a_model_is_not_opened_unless_the_caller_trusts_it(saved, tmp_path):
    """issue 33, point 1: a payload in vecnormalize.pkl runs when unpickled; load_sb3 takes the sidecar's
    obs_norm without opening it, refuses a model whose statistics are only a pickle, and runs it only with
    trust_pickles=True (then, not being a VecNormalize, it is refused after the fact)."""
    import pickle

    marker = tmp_path / "ran"
    vn = _vecnormalize(ENV_ID)
    st = {"mean": vn.obs_rms.mean.tolist(), "var": vn.obs_rms.var.tolist(), "epsilon": vn.epsilon,
          "clip_obs": vn.clip_obs}
    p = _copy(saved, tmp_path, {"algo": "PPO-norm", "sb3_algo": "PPO", "label": "PPO-norm", "obs_norm": st})
    (p.parent / "vecnormalize.pkl").write_bytes(pickle.dumps(_Payload(str(marker))))
    agent = load_sb3(p)
    assert isinstance(agent, NormalizedObservations) and not marker.exists()
    p.with_suffix(".json").write_text(json.dumps({"algo": "PPO-norm", "obs_norm": None}))
    with pytest.raises(ModelFileError, match=r"vecnormalize\.pkl: .* a pickle: unpickling it runs any code.*"
                                             r"trust_pickles=True.*or write them as obs_norm in .*final\.json"):
        load_sb3(p)
    with pytest.raises(ModelFileError, match="trust_pickles"):
        load_sb3(p, vecnormalize=p.parent / "vecnormalize.pkl")
    assert not marker.exists()
    with pytest.raises(ModelFileError, match=r"holds a TextIOWrapper"):
        load_sb3(p, trust_pickles=True)
    assert marker.exists()   # what trust_pickles=True means: the caller vouches for the file


def _rl_zoo_run(saved, tmp_path, args_text):
    """A folder laid out as rl_zoo3.train leaves it: <run>/<env>.zip and <run>/<env>/args.yml, no sidecar."""
    d, _, _ = saved
    run = tmp_path / "ppo" / "tissue_env-TherapyEasy-v0_1"
    (run / "tissue_env-TherapyEasy-v0").mkdir(parents=True)
    shutil.copyfile(d / "final.zip", run / "tissue_env-TherapyEasy-v0.zip")
    (run / "tissue_env-TherapyEasy-v0" / "args.yml").write_text(args_text)
    return run / "tissue_env-TherapyEasy-v0.zip"


def test_an_rl_zoo_run_loads_without_algo(saved, tmp_path):
    """RL Zoo writes the algorithm into args.yml (a YAML OrderedDict): load_sb3 reads it there."""
    from collections import OrderedDict

    import yaml

    p = _rl_zoo_run(saved, tmp_path, yaml.dump(OrderedDict([("algo", "ppo"), ("env", ENV_ID), ("seed", 0)])))
    m = load_sb3(p, env=ENV_ID)
    assert type(m).__name__ == "PPO"
    (p.parent / p.stem / "args.yml").write_text(yaml.dump(OrderedDict([("algo", "dqnx"), ("env", ENV_ID)])))
    with pytest.raises(ModelFileError, match="args.yml: algo = 'dqnx' is invalid"):
        load_sb3(p)


def test_an_rl_zoo_args_file_cannot_run_code(saved, tmp_path):
    """RL Zoo's enjoy reads args.yml with yaml.UnsafeLoader; load_sb3 reads it with SafeLoader plus the one
    OrderedDict tag RL Zoo writes, so a crafted file is refused and its payload never runs."""
    marker = tmp_path / "ran"
    p = _rl_zoo_run(saved, tmp_path, f"!!python/object/apply:os.system [\"touch {marker}\"]\n")
    with pytest.raises(ModelFileError, match="args.yml: cannot be read"):
        load_sb3(p)
    assert not marker.exists()
