"""The benchmark protocol (tissue_env.evaluation): what a leaderboard number rests on.

Seeds for training and for reporting are disjoint; the intervals cover a known
mean as often as they claim; paired differences pair the same patients; the
vector evaluation gives the same episodes as the plain loop; a model refuses
an env whose spaces it was not trained on.
"""
from __future__ import annotations

import numpy as np
import pytest

from agents import ConstantDose, Threshold, reference_policy
from tissue_env import evaluation as bench
from tissue_env.evaluation import (
    TEST_SEEDS,
    TRAIN_SEEDS,
    bootstrap_interval,
    evaluate,
    normalized,
    paired,
    summary,
    t_interval,
    wilson,
)

TOX = "tissue_env/TherapyToxicity-v0"


def test_train_validation_and_test_seeds_are_disjoint_and_large_enough():
    from tissue_env.evaluation import SPLITS, VALID_SEEDS

    assert not set(TRAIN_SEEDS) & set(TEST_SEEDS)
    assert not set(VALID_SEEDS) & set(TEST_SEEDS) and not set(VALID_SEEDS) & set(TRAIN_SEEDS)
    assert len(set(TEST_SEEDS)) >= 100 and len(set(TRAIN_SEEDS)) >= 100 and len(set(VALID_SEEDS)) >= 100
    assert SPLITS == {"train": TRAIN_SEEDS, "valid": VALID_SEEDS, "test": TEST_SEEDS}


def test_the_second_test_set_is_fresh_frozen_and_no_training_split():
    """TEST2_SEEDS (drawn 2026-12-24 for reporting a rule changed after the first test set was seen) overlaps no
    other set, keeps its documented range, and no env can draw training patients from it."""
    import gymnasium as gym

    from tissue_env.envs.patients import TEST2_SEEDS
    from tissue_env.evaluation import SPLITS, VALID_SEEDS

    assert TEST2_SEEDS == tuple(range(200_000, 200_200))
    for other in (TRAIN_SEEDS, VALID_SEEDS, TEST_SEEDS):
        assert not set(TEST2_SEEDS) & set(other)
    assert TEST2_SEEDS not in SPLITS.values() and "test2" not in SPLITS
    with pytest.raises(ValueError, match="patients"):
        gym.make("tissue_env/TherapyEasy-v0", patients="test2")


def test_the_patients_option_draws_every_episode_from_its_split_reproducibly():
    """``patients="train"``: every reset plays a training patient (the same episode as ``reset(seed=patient)``
    of a plain env), ``reset(seed=s)`` restarts the draws; the native vector env's workers draw too."""
    import gymnasium as gym

    from tissue_env.envs.vector_env import TherapyVectorEnv
    from tissue_env.evaluation import VALID_SEEDS

    env = gym.make("tissue_env/TherapyEasy-v0", patients="train")
    obs0, _ = env.reset(seed=5)
    first = [env.unwrapped.patient]
    for _ in range(7):
        env.reset()
        first.append(env.unwrapped.patient)
    assert all(p in TRAIN_SEEDS for p in first) and len(set(first)) > 1
    again, _ = env.reset(seed=5)
    assert env.unwrapped.patient == first[0]
    np.testing.assert_array_equal(obs0, again)
    plain = gym.make("tissue_env/TherapyEasy-v0")
    np.testing.assert_array_equal(plain.reset(seed=first[0])[0], obs0)
    with pytest.raises(ValueError, match="patients"):
        gym.make("tissue_env/TherapyEasy-v0", patients="tests")

    from tissue_env.envs.patients import PatientDraw

    venv = TherapyVectorEnv(2, preset="tissue_env/TherapyEasy-v0", workers=2, patients="valid")
    try:
        obs, _ = venv.reset(seed=0)   # env i seeded i; env 1 lives in the worker process
    finally:
        venv.close()
    for i in range(2):
        p = PatientDraw("valid").next(i)
        assert p in VALID_SEEDS
        np.testing.assert_array_equal(obs[i], plain.reset(seed=p)[0])


@pytest.mark.parametrize("interval", [t_interval, bootstrap_interval])
def test_interval_covers_a_known_mean_at_its_level(interval):
    # exponential returns (skewed, like episode returns): the 95 % interval of the mean of 40 draws
    # must contain the true mean in about 95 % of 400 repeats (binomial sd ~1.1 %: allow 90-99 %)
    rng = np.random.default_rng(7)
    hits = 0
    for i in range(400):
        x = rng.exponential(2.0, 40) - 5.0
        iv = interval(x) if interval is t_interval else interval(x, n_boot=1000, seed=i)
        hits += iv.lo <= -3.0 <= iv.hi
    assert 0.90 <= hits / 400 <= 0.99, hits


def test_wilson_interval_covers_and_stays_in_0_1():
    rng = np.random.default_rng(3)
    p, n = 0.1, 60
    hits = sum(lo <= p <= hi for lo, hi in (wilson(int(rng.binomial(n, p)), n) for _ in range(500)))
    assert 0.91 <= hits / 500 <= 0.99
    assert wilson(0, 20)[0] == 0.0 and wilson(20, 20)[1] == 1.0 and wilson(0, 20)[1] > 0.1


def test_paired_difference_uses_common_seeds_only():
    a = [{"seed": s, "return": float(s)} for s in range(10)]
    b = [{"seed": s, "return": float(s) - 1.0} for s in range(5, 15)]
    iv = paired(a, b)
    assert iv.n == 5 and iv.mean == pytest.approx(1.0) and iv.lo == pytest.approx(1.0)
    with pytest.raises(ValueError, match="share no seed"):
        paired(a, [{"seed": 99, "return": 0.0}])


def test_a_mean_over_seeds_that_agree_is_their_value_exactly():
    """Seeds that all kept the base policy are that policy bit for bit: their mean must not turn a tie into
    a told-apart difference by rounding (np.mean of five equal -6.79788674778359 is not that number)."""
    from studies.benchmark.leaderboard import algo_mean

    x = -6.79788674778359
    assert np.mean([x] * 5) != x                      # what the plain mean did
    assert bench.seed_mean([x] * 5) == x
    got = bench.seed_mean([[x, 1.0], [x, 2.0]], axis=0)
    assert got[0] == x and got[1] == 1.5               # a column where the seeds differ is their mean
    assert list(bench.seed_mean([[x, x], [1.0, 2.0]], axis=1)) == [x, 1.5]
    ref = [{"seed": s, "return": x + s, "steps": 10.0, "dose": 0.3} for s in range(6)]
    agent = algo_mean([[dict(r) for r in ref] for _ in range(5)])   # five seeds, all the reference
    d = paired(agent, ref)
    assert d.mean == 0.0 and d.lo == 0.0 and d.hi == 0.0          # level, not "beats"


def test_paired_difference_is_tighter_than_unpaired_on_common_patients():
    # two policies on the same 24 patients: patient-to-patient spread cancels in the paired difference
    seeds = TEST_SEEDS[:24]
    lo = evaluate(lambda c: ConstantDose(c, [0.15]), TOX, seeds, workers=2)
    hi = evaluate(lambda c: ConstantDose(c, [0.2]), TOX, seeds, workers=2)
    d = paired(hi, lo)
    unpaired = t_interval(bench.returns(hi)).hi - t_interval(bench.returns(hi)).lo + \
        t_interval(bench.returns(lo)).hi - t_interval(bench.returns(lo)).lo
    assert d.hi - d.lo < 0.75 * unpaired   # measured: 2.6 against 5.2


def test_vector_evaluation_gives_the_plain_loop_episodes():
    # a stateful policy (hysteresis) on 7 seeds over 3 envs: envs pick up new seeds mid-run
    seeds = TEST_SEEDS[:7]
    fac = lambda c: Threshold(c, f_on=0.25, f_off=0.1)  # noqa: E731
    plain = evaluate(fac, TOX, seeds)
    vec = evaluate(fac, TOX, seeds, n_envs=3)
    assert [r["seed"] for r in vec] == list(seeds)
    assert vec == plain


def test_evaluate_takes_an_agent_or_a_factory():
    from tissue_env.envs.therapy_env import make_registered

    agent = reference_policy(TOX, make_registered(TOX).config)
    a = evaluate(agent, TOX, TEST_SEEDS[:2])
    b = evaluate(lambda c: reference_policy(TOX, c), TOX, TEST_SEEDS[:2])
    assert a == b


def test_summary_reports_what_the_leaderboard_prints():
    seeds = TEST_SEEDS[:6]
    none = evaluate(lambda c: ConstantDose(c, [0.0]), TOX, seeds)
    ref = evaluate(lambda c: reference_policy(TOX, c), TOX, seeds)
    const = evaluate(lambda c: ConstantDose(c, [0.2]), TOX, seeds)
    zero, one = float(bench.returns(none).mean()), float(bench.returns(ref).mean())
    s = summary(ref, baseline=none, zero=zero, one=one)
    # the score of a third policy on the scale the other two set: the best constant lies between no therapy
    # and the reference (results/discrimination.md: -133.7, -6.1, -2.7), at its own mean's place
    c = summary(const, baseline=none, zero=zero, one=one)
    assert c["score"] == pytest.approx((float(bench.returns(const).mean()) - zero) / (one - zero))
    assert 0.5 < c["score"] < 1.0
    assert summary(none, zero=zero, one=one)["score"] == pytest.approx(0.0)
    assert s["n"] == 6
    assert s["paired"].mean == pytest.approx(float((bench.returns(ref) - bench.returns(none)).mean()))
    assert sum(v for v, _ in s["outcomes"].values()) == 6
    for k, (v, (lo, hi)) in s["outcomes"].items():
        assert k in bench.OUTCOMES and lo <= v / 6 <= hi
    assert normalized(-50.0, -100.0, 0.0) == pytest.approx(0.5)


def test_a_model_refuses_an_env_with_other_spaces(tmp_path):
    import json

    import stable_baselines3 as sb3

    from agents import load_sb3
    from tissue_env.envs.therapy_env import make_registered

    env = make_registered("tissue_env/TherapyHidden-v0")   # 2 therapies, biopsy observation
    model = sb3.PPO("MlpPolicy", env, n_steps=16, batch_size=16, device="cpu")
    model.save(tmp_path / "m.zip")
    (tmp_path / "m.json").write_text(json.dumps({"algo": "PPO", "env": "tissue_env/TherapyHidden-v0"}))
    assert load_sb3(tmp_path / "m.zip", env="tissue_env/TherapyHidden-v0") is not None
    with pytest.raises(ValueError, match="space"):
        load_sb3(tmp_path / "m.zip", env="tissue_env/TherapyToxicity-v0")


def test_the_fresh_test_study_plans_the_long_runs_and_baselines_on_test2_only(capsys):
    """studies.benchmark.fresh_test evaluates the leaderboard's baselines and every long run of a task on
    TEST2_SEEDS, keyed by the model's fingerprint, and refuses a task or a size it does not have."""
    from studies.benchmark import fresh_test

    plan = fresh_test.runs(["toxicity"], 3, "results", "models/zoo")
    agents = [r.config["agent"] for r in plan]
    assert agents[:3] == ["no_therapy", "best_constant", "reference"]
    long = [r for r in plan if "model" in r.config]
    assert long and all(r.config["label"].endswith("-long") and len(r.config["model_sha"]) == 16 for r in long)
    assert all(r.config["n"] == 3 and "test2" in r.key for r in plan)
    both = fresh_test.runs(["toxicity"], 3, "results", "models/zoo", "models/residual")   # the protocol's candidates
    res = [r for r in both if r.config.get("residual")]
    assert res and all(r.config["label"] == "PPO-norm-residual" for r in res)
    assert [r.key for r in both if not r.config.get("residual")] == [r.key for r in plan]
    for bad, what in ((["--tasks", "toxcity"], "--tasks"), (["--n", "0"], "--n"), (["--n", "201"], "--n")):
        with pytest.raises(SystemExit):
            fresh_test.parse_args(bad)
        assert what in capsys.readouterr().err
    with pytest.raises(ValueError, match="TEST2_SEEDS"):
        fresh_test.evaluate_one({"task": "toxicity", "agent": "reference", "n": 500, "results": "results"}, 0)


def test_the_leaderboard_headline_reports_the_fresh_set_from_its_file(tmp_path):
    """The headline's fresh-set line comes from results/fresh_test.json (the protocol's agent, mean of its
    seeds); no file, no line; a file of another shape is refused naming it."""
    import json

    from studies.benchmark.leaderboard import TEST_NOTE, fresh_note

    assert "two-stage" in TEST_NOTE and "once" not in TEST_NOTE
    assert fresh_note(tmp_path, ["toxicity"]) == []
    rows = [{"task": "toxicity", "agent": "PPO-norm-long (mean of 5 seeds)", "paired": "0.9 [-0.3, 2.1]",
             "minus_reference": "-1.2 [-2.0, -0.4]"},
            {"task": "toxicity", "agent": "PPO-norm-long_s0", "paired": "9.9 [9.0, 9.9]", "minus_reference": "-"}]
    (tmp_path / "fresh_test.json").write_text(json.dumps({"n": 100, "rows": rows}))
    lines = fresh_note(tmp_path, ["toxicity"])
    assert len(lines) == 2 and "0.9 [-0.3, 2.1] against the best constant" in lines[1]
    assert "TEST2_SEEDS[:100]" in lines[1]
    (tmp_path / "fresh_test.json").write_text("[1, 2]")
    with pytest.raises(ValueError, match="fresh_test.json"):
        fresh_note(tmp_path, ["toxicity"])
