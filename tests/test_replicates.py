"""Noise replicates: run_episode's replicate (the same patient with other luck) and the study built on it."""
import json

import numpy as np
import pytest

from agents import ConstantDose, reference_policy
from tissue_env.envs.therapy_env import make_registered
from tissue_env.evaluation import VALID_SEEDS, run_episode


class _Seen:
    """An agent that records what it is shown and doses by a policy underneath."""

    def __init__(self, inner):
        self.inner, self.obs = inner, []

    def predict(self, obs, state=None, episode_start=None, deterministic=True):
        self.obs.append(np.array(obs, copy=True))
        return self.inner.predict(obs, state, episode_start, deterministic)


def test_a_replicate_is_the_same_patient_with_other_luck():
    env = make_registered("tissue_env/TherapyResistance-v0", horizon=40).unwrapped
    seed = VALID_SEEDS[0]
    plain = run_episode(env, reference_policy("resistance", env.config), seed)
    # replicate 0 is the seed's own episode, record and all
    assert run_episode(env, reference_policy("resistance", env.config), seed, replicate=0) == plain
    seen = {}
    for r in (1, 2, 1):
        a = _Seen(reference_policy("resistance", env.config))
        rec = run_episode(env, a, seed, replicate=r)
        assert rec["replicate"] == r and rec["seed"] == seed and rec["variant"] == plain["variant"]
        if r in seen:   # the same replicate twice: the same episode, bit for bit
            assert rec == seen[r][0]
            assert all(np.array_equal(x, y) for x, y in zip(a.obs, seen[r][1]))
        seen[r] = (rec, a.obs)
    first = _Seen(reference_policy("resistance", env.config))
    run_episode(env, first, seed)
    # the same patient and starting tissue: the first observation is the seed's
    assert all(np.array_equal(seen[r][1][0], first.obs[0]) for r in (1, 2))
    # other luck: the tumour fractions part within the episode
    assert not np.array_equal(seen[1][1][-1], seen[2][1][-1])
    assert not np.array_equal(seen[1][1][-1], first.obs[-1])


class _Switch:
    """Doses ``d`` for the first ``k`` steps of an episode, then none."""

    def __init__(self, config, d, k):
        self.on, self.off, self.k, self.t = ConstantDose(config, [d]), ConstantDose(config, [0.0]), k, 0

    def predict(self, obs, state=None, episode_start=None, deterministic=True):
        self.t = 0 if episode_start is not None and episode_start[0] else self.t + 1
        return (self.on if self.t < self.k else self.off).predict(obs, state, episode_start, deterministic)


def test_replicates_are_common_random_numbers_for_two_policies():
    """Two policies' replicate r share its noise: while their doses agree their episodes agree bit for bit, and they
    part once the doses do (the noise comes from the replicate and the state, not from the agent)."""
    env = make_registered("tissue_env/TherapyResistance-v0", horizon=30).unwrapped
    a, b = _Seen(ConstantDose(env.config, [0.4])), _Seen(_Switch(env.config, 0.4, 10))
    run_episode(env, a, VALID_SEEDS[1], replicate=3)
    run_episode(env, b, VALID_SEEDS[1], replicate=3)
    assert all(np.array_equal(x, y) for x, y in zip(a.obs[:11], b.obs[:11]))
    assert not np.array_equal(a.obs[-1], b.obs[-1])
    other = _Seen(ConstantDose(env.config, [0.4]))
    run_episode(env, other, VALID_SEEDS[1], replicate=4)   # another replicate: other luck from the first step
    assert not np.array_equal(a.obs[1], other.obs[1])


@pytest.mark.parametrize("bad", [-1, 1.5, True, "1", None])
def test_a_bad_replicate_is_refused_before_the_env_is_reset(bad):
    env = make_registered("tissue_env/TherapyResistance-v0", horizon=10).unwrapped
    env.reset(seed=5)
    before = env.core.tissue.positions.copy()
    t0, patient = env.core.t, env.patient
    with pytest.raises(ValueError, match="replicate"):
        run_episode(env, ConstantDose(env.config, [0.0]), 7, replicate=bad)
    assert env.patient == patient and env.core.t == t0
    assert np.array_equal(env.core.tissue.positions, before)


def test_a_replicate_of_a_wrapped_env_is_refused_before_the_reset():
    import gymnasium as gym

    env = gym.make("tissue_env/TherapyResistance-v0", horizon=10)
    with pytest.raises(ValueError, match="bare TherapyEnv"):
        run_episode(env, ConstantDose(env.unwrapped.config, [0.0]), 7, replicate=1)
    assert env.unwrapped.core.t == 0 and env.unwrapped.patient is None
    assert run_episode(env, ConstantDose(env.unwrapped.config, [0.0]), 7)["seed"] == 7   # replicate 0 as before


def test_evaluate_plays_each_seed_r_times_seed_major_on_the_serial_and_forked_paths():
    """evaluate(replicates=R): the records are run_episode's replicates 0..R-1 of every seed, seed-major, and the
    forked workers give the same records as this process."""
    from tissue_env.evaluation import evaluate

    task = "tissue_env/TherapyResistance-v0"
    env = make_registered(task, horizon=12)
    seeds = list(VALID_SEEDS[:2])
    want = [run_episode(env, ConstantDose(env.config, [0.3]), s, replicate=r) for s in seeds for r in range(3)]
    agent = lambda c: ConstantDose(c, [0.3])   # noqa: E731
    got = evaluate(agent, task, seeds, overrides={"horizon": 12}, replicates=3)
    assert got == want and [r.get("replicate", 0) for r in got] == [0, 1, 2, 0, 1, 2]
    assert evaluate(agent, task, seeds, overrides={"horizon": 12}, replicates=3, workers=2, chunk=1) == want
    assert evaluate(agent, task, seeds, overrides={"horizon": 12}, replicates=1) == [want[0], want[3]]
    # replicates past those an earlier choice saw
    assert evaluate(agent, task, seeds, overrides={"horizon": 12}, replicates=2, first_replicate=1) == [
        want[1], want[2], want[4], want[5]]


@pytest.mark.parametrize("kw, field", [({"replicates": 0}, "replicates"), ({"replicates": 2.0}, "replicates"),
                                       ({"replicates": 2, "n_envs": 2}, "n_envs"),
                                       ({"first_replicate": -1}, "first_replicate"),
                                       ({"first_replicate": 1, "n_envs": 2}, "n_envs")])
def test_evaluate_refuses_bad_replicates_before_any_episode(kw, field):
    from tissue_env.evaluation import evaluate

    calls = []

    def factory(c):
        calls.append(c)
        return ConstantDose(c, [0.0])

    with pytest.raises(ValueError, match=field):
        evaluate(factory, "tissue_env/TherapyResistance-v0", VALID_SEEDS[:2], overrides={"horizon": 5}, **kw)
    assert calls == []


def test_a_failing_replicate_is_named_and_the_rest_kept():
    from tissue_env.evaluation import EvaluationError, evaluate

    class _Bad:
        def __init__(self, c):
            self.inner, self.n = ConstantDose(c, [0.2]), 0

        def predict(self, obs, state=None, episode_start=None, deterministic=True):
            self.n += 1
            if self.n > 5 * 2 + 1:   # the third episode: seed 0's replicate 2
                raise RuntimeError("boom")
            return self.inner.predict(obs, state, episode_start, deterministic)

    seeds = list(VALID_SEEDS[:2])
    with pytest.raises(EvaluationError, match=rf"seed {seeds[0]}, replicate 2") as e:
        evaluate(lambda c: _Bad(c), "tissue_env/TherapyResistance-v0", seeds, overrides={"horizon": 5}, replicates=3)
    assert len(e.value.records) == 2 and e.value.seed == seeds[0]
    assert e.value.pending == [(seeds[0], 2), (seeds[1], 0), (seeds[1], 1), (seeds[1], 2)]


def test_variance_components_recover_known_spreads():
    from studies.benchmark.replicates import components, counts

    rng = np.random.default_rng(0)
    patients = rng.normal(0.0, 2.0, size=(4000, 1))
    x = patients + rng.normal(0.0, 3.0, size=(4000, 6))
    within, between = components(x)
    assert abs(within - 3.0) < 0.05 and abs(between - 2.0) < 0.1
    # no patient effect: between floors at 0 rather than going imaginary
    assert components(rng.normal(0.0, 1.0, size=(50, 2)))[1] >= 0.0
    assert counts(10) == [1, 2, 4, 8, 10] and counts(8) == [1, 2, 4, 8] and counts(2) == [1, 2]


def test_the_study_runs_resumes_and_reports(tmp_path):
    from studies.benchmark import replicates

    argv = ["--n", "2", "--replicates", "2", "--workers", "1", "--out", str(tmp_path / "out"),
            "--runs", str(tmp_path / "runs")]
    js = replicates.main(argv)["resistance"]
    env = make_registered("tissue_env/TherapyResistance-v0").unwrapped
    ref = js["returns"]["reference"]
    assert np.array(ref).shape == (2, 2)
    # replicate 0 is the benchmark's episode: the reference's own record of the patient
    for i, s in enumerate(VALID_SEEDS[:2]):
        assert ref[i][0] == run_episode(env, reference_policy("resistance", env.config), s)["return"]
    assert ref[0][1] == run_episode(env, reference_policy("resistance", env.config), VALID_SEEDS[0],
                                    replicate=1)["return"]
    assert js["agent"] == json.loads(open("results/protocol_choice.json").read())["chosen"]["resistance"]
    md = (tmp_path / "out" / "replicates_valid.md").read_text()
    assert not list((tmp_path / "out").glob("replicates_valid_*"))
    assert "| resistance | 1 |" in md and "| resistance | 2 |" in md and "replicate 0 - the rest" in md
    n_files = len(list((tmp_path / "runs").glob("*.json")))
    assert n_files == 2 * (2 + len(js["agent_seeds"]))
    sm = js["summary"]
    assert sm["replicates"] == 2 and sm["n"] == 2 and sm["agent"] == js["agent"]
    agent = np.array(js["returns"][next(k for k in js["returns"] if k.endswith("seeds)"))])
    assert sm["minus_reference"][0] == pytest.approx(np.mean(agent.mean(axis=1) - np.array(ref).mean(axis=1)))
    assert sm["minus_reference_one"][0] == pytest.approx(np.mean(agent[:, 0] - np.array(ref)[:, 0]))
    # how every episode ended: 2 patients x 2 replicates, the agent's over its seeds
    assert sum(js["outcomes"]["reference"].values()) == 4
    agent_name = next(k for k in js["returns"] if k.endswith("seeds)"))
    assert sum(js["outcomes"][agent_name].values()) == 4 * len(js["agent_seeds"])
    assert set(js["outcomes"]["reference"]) <= {"extinct", "progression", "horizon", "collapse"}
    # the leaderboard's section reads the test split's reports only
    from studies.benchmark import leaderboard

    out = tmp_path / "out"
    assert leaderboard.report_replicates(out) == []
    (out / "replicates_test_x.json").write_text((out / "replicates_valid.json").read_text())
    text = "\n".join(leaderboard.report_replicates(out))
    assert f"| resistance | 2 | {js['agent']} | {sm['minus_reference_one'][0]:+.2f} [" in text
    assert js["models"] == "models/residual"
    other = json.loads((out / "replicates_valid.json").read_text())
    other["tasks"]["resistance"]["models"] = "models/residual_zero"
    (out / "replicates_test_y.json").write_text(json.dumps(other))
    text = "\n".join(leaderboard.report_replicates(out))   # a candidate from another folder is named as such
    assert f"| resistance | 2 | {js['agent']} (models/residual_zero) |" in text
    assert f"| resistance | 2 | {js['agent']} | " in text
    # a second call resumes: nothing is run again, the same numbers come back
    mtimes = {p: p.stat().st_mtime_ns for p in (tmp_path / "runs").glob("*.json")}
    assert replicates.main(argv)["resistance"]["returns"] == js["returns"]
    assert {p: p.stat().st_mtime_ns for p in (tmp_path / "runs").glob("*.json")} == mtimes


@pytest.mark.parametrize("argv, field", [(["--replicates", "1"], "--replicates"), (["--n", "1"], "--n"),
                                         (["--tasks", "nope"], "--tasks"), (["--n", "101"], "--n"),
                                         (["--tag", "a/b"], "--tag")])
def test_bad_study_arguments_are_refused(argv, field, capsys):
    from studies.benchmark import replicates

    with pytest.raises(SystemExit):
        replicates.parse_args(argv)
    assert field in capsys.readouterr().err


def test_the_docs_quote_the_replicate_figures_as_measured():
    """docs/benchmark.md's luck section quotes, per task, the agent minus the reference on one episode and on every
    replicate of the test patients; a rerun that moves them fails here with the figure the file gives now."""
    from pathlib import Path

    root = Path(__file__).resolve().parents[1]
    page = " ".join((root / "docs" / "benchmark.md").read_text().split())
    files = sorted((root / "results").glob("replicates_test*.json"))
    assert files, "results/replicates_test*.json: run python -m studies.benchmark.replicates --split test"
    seen = set()
    for path in files:
        for task, v in json.loads(path.read_text())["tasks"].items():
            sm = v["summary"]
            for key in ("minus_reference_one", "minus_reference"):
                m, lo, hi = sm[key]
                phrase = f"{m:+.2f} [{lo:.2f}, {hi:.2f}]"
                assert phrase in page, (path.name, task, key, phrase)
            seen.add(task)
            if path.name in ("replicates_test.json", "replicates_test_others.json"):   # the protocol's agents
                oc = v["outcomes"]
                agent = next(k for k in oc if k.endswith("seeds)"))
                n_a, n_r = sum(oc[agent].values()), sum(oc["reference"].values())
                fail = {"resistance": ("progressed", "progression"), "hidden": ("fixed", "fixed"),
                        "collateral": ("collapsed", "collapse")}.get(task)
                if fail:
                    phrase = (f"{fail[0]} {oc[agent].get(fail[1], 0):,} of {n_a:,}; "
                              f"{oc['reference'].get(fail[1], 0):,} of {n_r:,}")
                    assert phrase in page, (path.name, task, "outcomes", phrase)
    assert seen == {"resistance", "toxicity", "collateral", "hidden"}
