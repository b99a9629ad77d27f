"""The offline track: the dose grid, the behaviour policies' probabilities, Minari round trips, the OPE
estimators on cases with known answers, and a tiny train-and-evaluate run."""
import json

import gymnasium as gym
import numpy as np
import pytest

import agents
import tissue_env  # noqa: F401
from agents.behaviour import BEHAVIOURS, behaviour_policy
from studies.offline.datasets import clinic
from tissue_env import evaluation as bench
from tissue_env.envs.presets import preset
from tissue_env.offline import data, ope
from tissue_env.offline.grid import DoseGrid, OnGrid

pytest.importorskip("minari")
pytest.importorskip("h5py")


def test_grid_indices_and_noisy_distributions():
    g = DoseGrid(preset("collateral"))
    assert g.n == 216 and g.k == 3
    for i in (0, 7, 100, 215):
        assert g.index(g.doses[i]) == i
    assert g.indices(g.doses).tolist() == list(range(g.n))
    p = g.noisy([0.41, 1.0, 0.6], 0.1)
    assert p.sum() == pytest.approx(1.0) and np.argmax(p) == g.index([0.4, 1.0, 0.6])
    q = g.noisy([0.41, 1.0, 0.6], 0.0)
    assert q.max() == 1.0 and np.argmax(q) == g.index([0.4, 1.0, 0.6])
    with pytest.raises(ValueError, match="sigma = -0.1 is invalid"):
        g.noisy([0, 0, 0], -0.1)
    assert DoseGrid(preset("toxicity")).n == 11


def test_behaviour_policies_know_their_probabilities_and_repeat():
    env = gym.make("tissue_env/TherapyHidden-v0", fidelity="faster")
    cfg = env.unwrapped.config
    for name in BEHAVIOURS:
        runs = []
        for _ in range(2):
            pol = behaviour_policy("tissue_env/TherapyHidden-v0", name, cfg, seed=3)
            obs, _ = env.reset(seed=5)
            acts = []
            for t in range(4):
                a, _ = pol.predict(obs, None, np.array([t == 0]))
                p = pol.last_p[0]
                assert p.sum() == pytest.approx(1.0) and p[pol.last_index[0]] > 0
                assert np.allclose(pol.grid.doses[pol.last_index[0]], a)
                acts.append(a.tolist())
                obs, *_ = env.step(a)
            runs.append(acts)
        assert runs[0] == runs[1], name   # seeded by the episode's first observation
    with pytest.raises(ValueError, match="behaviour = 'expert' is invalid"):
        behaviour_policy("tissue_env/TherapyHidden-v0", "expert", cfg)
    assert behaviour_policy("tissue_env/TherapyHidden-v0", "random", cfg).distribution(obs).max() == 1 / 36


@pytest.fixture(scope="module")
def tiny(tmp_path_factory):
    """Three logged toxicity episodes per behaviour, written as Minari datasets."""
    root = tmp_path_factory.mktemp("offline")
    eps = {}
    for b in ("reference-high", "random"):
        eps[b] = data.generate("toxicity", clinic("toxicity", b), episodes=3, workers=1, progress=False)
        data.write_dataset(eps[b], "toxicity", b, root / "data")
    return root, eps


def test_dataset_round_trip_keeps_spaces_infos_and_probabilities(tiny):
    root, eps = tiny
    ds = data.load("toxicity", "reference-high", root / "data")
    env = data.make_env("toxicity")
    assert ds.total_episodes == 3 and ds.observation_space == env.observation_space
    assert ds.action_space == env.action_space
    _, info = env.reset(seed=0)
    grid = DoseGrid(env.unwrapped.config)
    logged = ope.episodes(ds)
    pol = behaviour_policy("tissue_env/TherapyToxicity-v0", "reference-high", env.unwrapped.config)
    replay = ope.replay_probs(pol, logged, grid)
    for e, src, rp, mine in zip(ds.iterate_episodes(), eps["reference-high"], replay, logged):
        n = len(e.rewards)
        assert set(info) | set(data.EXTRA_INFO) <= set(e.infos)
        assert all(len(e.infos[k]) == n + 1 for k in e.infos)
        prob = e.infos["behaviour_prob"]
        assert np.isnan(prob[0]) and np.all((prob[1:] > 0) & (prob[1:] <= 1))
        idx = e.infos["action_index"][1:]
        assert np.allclose(grid.doses[idx], e.actions)              # the action is the grid entry logged
        assert np.allclose(rp[np.arange(n), idx], prob[1:])          # the policy, replayed, gives the same
        assert set(e.infos["patient"]) <= set(bench.TRAIN_SEEDS)
        assert np.allclose(e.rewards, src["rewards"]) and e.infos["reason"][-1] == e.infos["end"][-1]
        assert mine["prob"].tolist() == prob[1:].tolist()


def test_manifest_lists_checksums_and_keeps_intact_datasets(tmp_path, capsys):
    from studies.offline import datasets as od

    argv = ["--root", str(tmp_path / "d"), "--out", str(tmp_path / "r"), "--tasks", "toxicity",
            "--behaviours", "random", "--episodes", "2", "--workers", "1"]
    od.main(argv)
    man = json.loads((tmp_path / "r" / "offline_manifest.json").read_text())["datasets"]
    e = man["tissue_env/toxicity/random-v0"]
    assert e["episodes"] == 2 and e["steps"] > 0 and all(len(f["sha256"]) == 64 for f in e["files"])
    od.main(argv)
    assert "kept" in capsys.readouterr().out
    (tmp_path / "d" / e["files"][0]["path"]).write_bytes(b"corrupt")
    assert not od.intact(e, tmp_path / "d")


def _bandit(n, rng, p_b=None):
    """Two steps; the state x in {0, 1} is drawn at the start and kept; reward 1 when the action (of 3)
    equals x.  Behaviour: uniform (or p_b)."""
    eps = []
    p_b = np.full(3, 1 / 3) if p_b is None else p_b
    for _ in range(n):
        x = rng.integers(2)
        a = rng.choice(3, size=2, p=p_b)
        obs = np.array([[0.0, x], [0.5, x], [1.0, x]])
        eps.append({"obs": obs, "action": a, "reward": (a == x).astype(float), "prob": p_b[a]})
    return eps


def test_ope_estimators_find_known_values():
    rng = np.random.default_rng(0)
    eps = _bandit(3000, rng)
    # target "a = x" (value 2) and "a = 0" (value 2 P(x = 0) = 1), deterministic; and the behaviour itself
    right = [np.eye(3)[[int(e["obs"][0, 1])] * 2] for e in eps]
    zero = [np.eye(3)[[0, 0]] for e in eps]
    unif = [np.full((2, 3), 1 / 3) for e in eps]
    mc = np.mean([e["reward"].sum() for e in eps])
    own = ope.importance(eps, unif)
    assert own["pdis"] == pytest.approx(mc, abs=1e-12) and own["wis"] == pytest.approx(mc, abs=1e-12)
    values, Q, _ = ope.fqe(eps, [right, zero, unif], 3, steps=1500, hidden=32, batch=256, lr=3e-3, polyak=0.05)
    for c, (probs, truth) in enumerate(((right, 2.0), (zero, 1.0), (unif, 2 / 3))):
        r = ope.importance(eps, probs)
        assert r["pdis"] == pytest.approx(truth, abs=0.15), ("pdis", c)
        assert r["wis"] == pytest.approx(truth, abs=0.1), ("wis", c)
        assert values[c] == pytest.approx(truth, abs=0.1), ("fqe", c)
        assert ope.doubly_robust(eps, probs, Q[c]) == pytest.approx(truth, abs=0.1), ("dr", c)
    assert ope.importance(eps, right)["matched"] < len(eps)   # most trajectories do not follow the target


def test_tiny_train_load_and_evaluate(tiny, tmp_path):
    from studies.offline import train as offline_train

    root, _ = tiny
    offline_train.main(["--root", str(root / "data"), "--models", str(tmp_path / "m"), "--manifest",
                        str(tmp_path / "none.json"), "--tasks", "toxicity", "--behaviours", "random",
                        "--steps", "20", "--hidden", "16", "--workers", "1"])
    env = gym.make("tissue_env/TherapyToxicity-v0", fidelity="faster")
    for lr in ("bc", "cql", "iql", "td3bc"):
        d = tmp_path / "m" / "toxicity" / f"{lr}-random"
        meta = json.loads((d / "final.json").read_text())
        assert meta["task_id"] == "tissue_env/TherapyToxicity-v0" and meta["behaviour"] == "random"
        agent = agents.load_offline(d, env=env)
        obs, _ = env.reset(seed=0)
        a, _ = agent.predict(obs)
        assert env.action_space.contains(a)
        b, _ = agent.predict(np.stack([obs, obs]))
        assert b.shape == (2, 1) and np.allclose(b[0], a)
        rec = bench.evaluate(lambda cfg, d=d: agents.load_offline(d, env=env), "tissue_env/TherapyToxicity-v0",
                             bench.TEST_SEEDS[:2], overrides={"fidelity": "faster"})
        assert len(rec) == 2 and all(np.isfinite(r["return"]) for r in rec)
    with pytest.raises(ValueError, match="a model of tissue_env/TherapyToxicity-v0; the env is"):
        agents.load_offline(tmp_path / "m" / "toxicity" / "bc-random", env="tissue_env/TherapyCollateral-v0")
    with pytest.raises(agents.ModelFileError, match="final.json"):
        agents.load_offline(tmp_path, env=env)
    g = OnGrid(agents.ConstantDose(env.unwrapped.config, [0.43]), env.unwrapped.config)
    a, _ = g.predict(obs)
    assert np.allclose(a, [0.4]) and g.last_p[0][4] == 1.0
