"""The therapy tasks: the clinic's state (PK, toxicity, biopsies, patients),
rewards without a fail-fast exploit, the one action codec and observation
layout, and, at CI size, that every task's reference policy beats its best
constant dose (the full table: python -m studies.tasks.discrimination)."""
import dataclasses
import math

import gymnasium as gym
import numpy as np
import pytest

import tissue_env  # noqa: F401
from agents import ConstantDose, NoTherapy, reference_policy
from tissue_env.envs import ENV_IDS, PK, TASKS, Biopsy, Therapy, TherapyEnv, Toxicity, Variant, Variation, preset
from tissue_env.envs import env_id as envs_env_id
from tissue_env.envs.codec import ActionCodec
from tissue_env.envs.config import WORK_BUDGET, UnknownFieldError
from tissue_env.envs.layout import obs_layout
from tissue_env.envs.tasks import TASK_CARDS
from tissue_env.evaluation import TEST_SEEDS, TRAIN_SEEDS, evaluate, paired, returns
from tissue_env.sim import CellType, WorkBudgetError

NEW = [f"tissue_env/{c.id}" for c in TASK_CARDS.values()]
QUICK = dict(horizon=8, warmup=0.5)


def episode(env, agent, seed):
    obs, info = env.reset(seed=seed)
    state, start, ret, infos = None, True, 0.0, [info]
    while True:
        a, state = agent.predict(obs, state, np.array([start]))
        start = False
        obs, r, term, trunc, info = env.step(a)
        ret += r
        infos.append(info)
        if term or trunc:
            return ret, infos


# ----------------------------------------------------------------- registry
def test_tasks_are_listed_and_documented_and_every_id_has_a_line():
    assert set(TASKS) == set(ENV_IDS)
    for env_id in NEW:
        assert env_id in TASKS and not TASKS[env_id].startswith("sanity")
    for name in ("default", "symmetric", "discrete", "image", "liquid", "easy"):
        env_id = envs_env_id(name)
        assert TASKS[env_id].startswith("sanity")
    for card in TASK_CARDS.values():
        assert card.tradeoff and card.reference and card.id in card.text()
    assert "## Episode End" in TherapyEnv.__doc__ and "## Version History" in TherapyEnv.__doc__


def test_task_cards_carry_no_measured_figures():
    """A card is shipped text that results/discrimination.md prints under its
    own table: a measured return or interval written into it goes stale on
    the next run (the collateral card kept pre-Delaunay-fix figures), so the
    figures stay in the results file."""
    import re

    interval = re.compile(r"[-+]?\d+\.\d+ \[[-+]?\d+\.\d+, [-+]?\d+\.\d+\]")
    for name, card in TASK_CARDS.items():
        text = card.text()
        assert not interval.search(text), f"{name}: card quotes {interval.search(text).group()}"
        assert "Measured on" not in text, f"{name}: card quotes a measurement"


def test_reference_policy_for_every_task_and_a_clear_error_otherwise():
    for env_id in NEW:
        cfg = gym.make(env_id).unwrapped.config
        assert hasattr(reference_policy(env_id, cfg), "predict")
    with pytest.raises(ValueError, match="no reference policy; allowed"):
        reference_policy("tissue_env/Therapy-v0", preset())


# ------------------------------------------------------------- codec/layout
def test_two_type_layout_is_the_layout_the_presets_always_had():
    assert obs_layout(preset()).names == ("f", "n_over_n0", "area_r", "area_m", "perim_r", "perim_m", "q_r", "q_m",
                                          "pressure_r", "pressure_m", "dose_raise_a0", "dose_lower_p0",
                                          "time_fraction")


def test_layout_names_every_entry_for_three_types_pk_toxicity_biopsy_and_privileged():
    res = obs_layout(preset("resistance")).names
    assert res[:3] == ("f", "f_m", "f_x") and "area_x" in res and "pressure_x" in res
    tox = obs_layout(preset("toxicity", privileged=True)).names
    assert "effect_raise_a0" in tox and "toxicity" in tox and "tox_gain" in tox
    bio = obs_layout(preset("hidden")).names
    assert bio[0] == "marker" and "biopsy_q_m" in bio and "biopsy_age" in bio and "f" not in bio
    for env_id in NEW:
        env = gym.make(env_id, **QUICK)
        obs, _ = env.reset(seed=0)
        assert obs.shape == env.observation_space.shape == (len(env.unwrapped.observation_names),)
        assert env.observation_space.contains(obs)


@pytest.mark.parametrize("mode", ["box", "symmetric", "discrete"])
def test_codec_batched_equals_single_and_inverts(mode):
    codec = ActionCodec(preset(action=mode))
    codec.space.seed(0)
    acts = [codec.space.sample() for _ in range(20)]
    single = np.array([codec.doses(a) for a in acts])
    assert np.array_equal(codec.doses_batch(np.array(acts)), single)
    for d in single:
        assert np.allclose(codec.doses(codec.action(d)), d, atol=1e-6)


def test_discrete_actions_refuse_floats_with_fractions_and_out_of_range():
    codec = ActionCodec(preset(action="discrete"))
    assert codec.doses(np.int64(5)).tolist() == [1.0, 0.5]
    for bad in (2.5, 9, -1, np.array([1, 2]), True):
        with pytest.raises(ValueError, match="integer in"):
            codec.doses(bad)


# ------------------------------------------------------------------- clinic
def test_pk_concentration_and_saturating_effect():
    cfg = preset(**QUICK, pk=PK(tau=2.0, ec50=0.5))
    env = TherapyEnv(cfg)
    env.reset(seed=0)
    ix = env.unwrapped.core.layout.index
    c, decay = 0.0, math.exp(-1.0 / 2.0)
    for d in (1.0, 1.0, 0.0, 0.0, 0.5):
        obs, *_ = env.step(np.array([d, 0.0], np.float32))
        c = c * decay + d
        assert obs[ix["effect_raise_a0"]] == pytest.approx(c / (c + 0.5), rel=1e-6)
        assert obs[ix["effect_lower_p0"]] == 0.0
    # the tissue feels the effect, not the dose: after a pause the mutant's a0 is still raised
    a0_m = env.core.tissue.types[1].a0
    assert a0_m > preset().mutant.a0


def test_toxicity_accumulates_recovers_and_ends_the_episode_as_a_failure():
    th = (Therapy("inert", {"Dr": 0.0}, cost=0.0, toxicity=0.3),)   # toxic, and moves nothing
    cfg = preset(**{**QUICK, "horizon": 50}, therapies=th, toxicity=Toxicity(limit=1.0, tau=4.0))
    env = TherapyEnv(cfg)
    env.reset(seed=0)
    T, rows = 0.0, []
    for _ in range(50):
        obs, r, term, trunc, info = env.step(np.array([1.0], np.float32))
        T = T * math.exp(-1 / 4.0) + 0.3 * 1.0
        rows.append((info["toxicity"], T))
        if term:
            break
    assert all(a == pytest.approx(b) for a, b in rows)
    assert info["reason"] == "toxicity" and term
    assert r <= -cfg.failure_rate * (50 - info["control_step"]) + 1e-9


def test_biopsy_sees_samples_late_and_never_changes_the_trajectory():
    bio = preset(**{**QUICK, "horizon": 12}, observation="biopsy", biopsy=Biopsy(every=4, cells=20, delay=2))
    ex = preset(**{**QUICK, "horizon": 12})
    eb, ee = TherapyEnv(bio), TherapyEnv(ex)
    ob, _ = eb.reset(seed=3)
    ee.reset(seed=3)
    ix = eb.core.layout.index
    assert ob[ix["biopsy_age"]] == 1.0 and ob[ix["biopsy_new"]] == 0.0   # the first result is 2 steps away
    news = []
    for _ in range(1, 12):
        ob, *_ = eb.step(np.array([0.5, 0.5], np.float32))
        ee.step(np.array([0.5, 0.5], np.float32))
        news.append(ob[ix["biopsy_new"]] == 1.0)
        assert 0 <= ob[ix["biopsy_f_m"]] <= 1 and ob[ix["marker"]] > 0
    assert [t for t, n in zip(range(1, 12), news) if n] == [2, 6, 10]   # taken at 0, 4, 8; seen 2 steps later
    assert np.array_equal(eb.core.tissue.positions, ee.core.tissue.positions)   # sampling used its own stream


def test_biopsy_fractions_are_binomial():
    env = TherapyEnv(preset(**{**QUICK, "horizon": 200}, observation="biopsy",
                            biopsy=Biopsy(every=1, cells=25, delay=0, morphology_noise=0.0)))
    env.reset(seed=0)
    ix = env.core.layout.index
    xs, fs = [], []
    for _ in range(120):
        ob, r, term, trunc, info = env.step(np.array([0.0, 0.0], np.float32))
        xs.append(round(ob[ix["biopsy_f_m"]] * 25))
        fs.append(info["f"])
        if term or trunc:
            break
    xs, fs = np.array(xs), np.array(fs)
    # a sample of 25 from ~100 cells without replacement: mean 25 f, variance below 25 f (1 - f)
    assert abs((xs - 25 * fs).mean()) < 3 * np.sqrt((25 * fs * (1 - fs)).mean() / len(xs)) + 0.2
    assert ((xs - 25 * fs) ** 2).mean() < 1.2 * (25 * fs * (1 - fs)).mean()


def test_patients_are_drawn_from_the_seed():
    env = gym.make("tissue_env/TherapyHidden-v0")
    draws = []
    for seed in (0, 0, 1, 2, 3, 4, 5):
        env.reset(seed=seed)
        draws.append(env.unwrapped.core.patient.as_dict())
    assert draws[0] == draws[1] and draws[0] != draws[2]
    assert {d["variant"] for d in draws} == {"a0", "p0"}
    var = preset("hidden").variation
    for d in draws:
        lo, hi = dict(var.variants[0].shifts if d["variant"] == "a0" else var.variants[1].shifts)[d["variant"]]
        assert lo <= d["shifts"][d["variant"]] <= hi
        assert all(0.95 <= f <= 1.05 for f in d["factors"].values())


def test_resistant_clone_and_mutation_in_the_resistance_task():
    env = gym.make("tissue_env/TherapyResistance-v0")
    obs, info = env.reset(seed=0)
    ct = env.unwrapped.core.tissue.cell_types
    assert (ct == 2).sum() == round(0.05 * round(0.5 * 100)) and info["f_x"] > 0
    assert env.unwrapped.core.tissue.growth.mutation == ((1, 2, 0.002),)
    tr = env.unwrapped.core.tissue.types
    env.step(np.array([1.0], np.float32))
    assert env.unwrapped.core.tissue.types[2] == tr[2]        # the drug does not move the resistant type
    assert env.unwrapped.core.tissue.types[1].p0 < tr[1].p0    # it moves the sensitive one


def test_targeted_therapies_act_on_their_own_phenotype_only():
    cfg = preset("hidden")
    r0, m0 = cfg.cell_types([0, 0], variant="p0", variant_shifts={"p0": 0.4})[:2]
    r, m = cfg.cell_types([1, 0], variant="p0", variant_shifts={"p0": 0.4})[:2]   # raise_a0 misses a p0 mutant
    assert m == m0 and r.a0 == pytest.approx(r0.a0 + 0.5)
    r, m = cfg.cell_types([0, 1], variant="p0", variant_shifts={"p0": 0.4})[:2]   # lower_p0 hits it
    assert m.p0 == pytest.approx(m0.p0 - 0.8) and r.p0 == pytest.approx(r0.p0 - 0.08)


# ---------------------------------------------------------------- validation
@pytest.mark.parametrize("kw, field", [
    (dict(mutation_rate=1.5), "mutation_rate"), (dict(mutation_rate=0.1), "need a resistant"),
    (dict(pk=PK(tau=1.0)), None), (dict(f_resistant=0.1), "need a resistant"),
    (dict(observation="biopsy"), "together with a Biopsy"), (dict(biopsy=Biopsy()), "together with a Biopsy"),
    (dict(observation="biopsy", biopsy=Biopsy(cells=500)), "Biopsy.cells = 500"),
    (dict(therapies=(Therapy("t", {"a0": 0.1}, toxicity=0.1),)), "TherapyConfig.toxicity is None"),
    (dict(therapies=(Therapy("t", {"a0": 0.1}, target="zz"),)), "variants"),
    (dict(dt=1e-9), "WORK_BUDGET"), (dict(n0=10 ** 9), "n0"), (dict(dt=0.005, warmup=1000.0, n0=20000), "WORK_BUDGET"),
    (dict(mutant=CellType(v0=50.0)), "v0 \\* dt"), (dict(progression=1.5), "progression"),
])
def test_new_fields_are_validated_with_their_name(kw, field):
    if field is None:
        preset(**kw)
        return
    with pytest.raises(ValueError, match=field):
        preset(**kw)


@pytest.mark.parametrize("make, field", [
    (lambda: PK(tau=0.0), "PK.tau"), (lambda: PK(ec50=-1.0), "PK.ec50"), (lambda: Toxicity(limit=0.0), "limit"),
    (lambda: Biopsy(cells=0), "Biopsy.cells"), (lambda: Biopsy(every=0), "Biopsy.every"),
    (lambda: Biopsy(delay=-1), "Biopsy.delay"), (lambda: Variant("v", {"zz": (0, 1)}), "zz"),
    (lambda: Variant("v", {"a0": (1, 0)}), "low <= high"), (lambda: Variation(spread=0.9), "spread"),
    (lambda: Therapy("t", {"a0": 0.1}, acts_on="both"), "acts_on"), (lambda: CellType(a0=True), "a0 = True"),
    (lambda: Therapy("t", {"a0": 0.1}, selectivity=Therapy("u", {"a0": 0.1})), "real number in \\[0, 1\\]"),
])
def test_clinic_dataclasses_validate(make, field):
    with pytest.raises(ValueError, match=field):
        make()


def test_unknown_fields_give_the_same_error_everywhere():
    for call in (lambda: preset(foo=1), lambda: gym.make("tissue_env/Therapy-v0", foo=1),
                 lambda: TherapyEnv(preset(), foo=1)):
        with pytest.raises(UnknownFieldError, match="no field.*foo"):
            call()
    with pytest.raises(TypeError, match="foo"):
        tissue_env.envs.TherapyConfig(foo=1)


def test_stiff_types_substep_in_the_warm_up_and_huge_ones_are_refused_at_construction():
    env = TherapyEnv(preset(n0=40, warmup=0.5, resident=CellType(p0=3.3, K=50.0), mutant=CellType(a0=0.8, K=50.0)))
    env.reset(seed=0)                       # dt above the guard's bound: split into substeps, not refused
    env.step(np.zeros(2, np.float32))
    env = TherapyEnv(preset(n0=40, warmup=0.5, dt=0.05, control_interval=1.0))   # above the bound at K = 1 too
    env.reset(seed=0)
    env.step(np.zeros(2, np.float32))
    with pytest.raises(ValueError, match="n0 >= 32 at this n_bounds"):
        preset(n0=16)
    with pytest.raises(ValueError, match="substeps the stability guard needs"):
        preset(resident=CellType(p0=5.5, K=1e5), mutant=CellType(a0=0.8, K=1e5), warmup=100.0)
    assert WORK_BUDGET > 0


def test_tumour_bounds_are_checked_only_where_the_tumour_plays():
    from tissue_env.envs.parallel_env import TherapyParallelEnv

    cfg = preset(mutant=CellType(a0=0.05), tumour_shifts={"a0": 0.1})   # a tumour agent could push a0 below 0
    TherapyEnv(cfg)                                                         # fine for one clinician
    with pytest.raises(ValueError, match="tumour_shifts"):
        TherapyParallelEnv(cfg, tumour=True)


def test_step_after_the_end_raises_in_every_env():
    from tissue_env.envs.parallel_env import TherapyParallelEnv

    env = TherapyEnv(preset(n0=40, horizon=2, warmup=0.5))
    env.reset(seed=0)
    env.step(np.zeros(2, np.float32))
    _, _, term, trunc, _ = env.step(np.zeros(2, np.float32))
    assert trunc
    with pytest.raises(RuntimeError, match="after the episode ended"):
        env.step(np.zeros(2, np.float32))
    penv = TherapyParallelEnv(preset(n0=40, horizon=1, warmup=0.5))
    penv.reset(seed=0)
    penv.step({a: np.zeros(1, np.float32) for a in penv.agents})
    with pytest.raises(RuntimeError, match="after the episode ended"):
        penv.step({})


def test_human_render_without_matplotlib_is_refused_at_make(monkeypatch):
    import importlib.util

    real = importlib.util.find_spec
    monkeypatch.setattr(importlib.util, "find_spec", lambda n, *a: None if n == "matplotlib" else real(n, *a))
    with pytest.raises(ImportError, match="plot"):
        TherapyEnv(preset(), render_mode="human")


# ------------------------------------------------------------------- rewards
def test_failure_is_charged_to_the_horizon():
    cfg = preset(n0=40, f0=0.4, warmup=0.5, horizon=300)
    env = TherapyEnv(cfg)
    ret, infos = episode(env, NoTherapy(cfg), seed=0)
    last = infos[-1]
    assert last["reason"] == "fixed"
    steps = last["control_step"]
    # at least the worst per-step payment for every step it did not play
    assert ret <= -cfg.worst_step * (300 - steps) - 0.4 * steps * 0.5


@pytest.mark.slow
@pytest.mark.parametrize("env_id", NEW)
def test_no_policy_gains_by_failing_early(env_id):
    # per seed: the best return among policies whose episode failed is below the best among those that did not
    cfg = gym.make(env_id).unwrapped.config
    k = len(cfg.therapies)
    pols = {f"const{d}": (lambda c, d=d: ConstantDose(c, [d] * k)) for d in (0.0, 0.25, 0.5, 0.75, 1.0)}
    pols["reference"] = lambda c: reference_policy(env_id, c)
    seeds = list(TRAIN_SEEDS[:4])
    recs = {n: evaluate(f, env_id, seeds, workers=2) for n, f in pols.items()}
    compared = 0
    for i, s in enumerate(seeds):
        failed = [r[i]["return"] for r in recs.values() if r[i]["outcome"] in ("fixed", "progression", "toxicity",
                                                                               "collapse")]
        ok = [r[i]["return"] for r in recs.values() if r[i]["outcome"] in ("extinct", "horizon")]
        if failed and ok:
            compared += 1
            assert max(failed) < max(ok), (env_id, s, failed, ok)
    assert compared >= 2


# ------------------------------------------------------------ discrimination
# best constants of the grid (results/discrimination.md) and their neighbours, on test seeds at CI size
CI_CONSTANTS = {
    "resistance": [(0.6,), (0.7,), (0.8,)],
    "toxicity": [(0.1,), (0.2,), (0.3,)],
    "hidden": [(0.0, 1.0), (1.0, 0.0), (1.0, 1.0)],
}


@pytest.mark.slow
@pytest.mark.parametrize("name", list(CI_CONSTANTS))
def test_reference_beats_the_best_constant(name):
    env_id = envs_env_id(name)
    # resistance's returns spread widely (progression is charged to the horizon): on 24 patients its paired
    # interval reached below 0 (+19.4 [-7.3, 46.1]); on 100, as the leaderboard's claim, it does not
    seeds = list(TEST_SEEDS[:100 if name == "resistance" else 24])
    ref = evaluate(lambda c: reference_policy(env_id, c), env_id, seeds, workers=2)
    best = max((evaluate(lambda c, d=d: ConstantDose(c, list(d)), env_id, seeds, workers=2)
                for d in CI_CONSTANTS[name]), key=lambda r: returns(r).mean())
    d = paired(ref, best)
    assert d.lo > 0, (name, str(d))   # beats as the leaderboard says it: the paired 95 % interval lies above 0


def test_configs_pickle_with_their_clinic():
    import pickle

    for name in ("resistance", "toxicity", "collateral", "hidden"):
        cfg = preset(name)
        assert pickle.loads(pickle.dumps(cfg)) == cfg
        assert dataclasses.replace(cfg, horizon=5).horizon == 5


@pytest.mark.parametrize("env_id", NEW)
def test_reference_policies_act_on_batches_from_the_vector_env(env_id):
    venv = gym.make_vec(env_id, num_envs=2, **QUICK)
    obs, _ = venv.reset(seed=0)
    agent = reference_policy(env_id, venv.unwrapped.config if hasattr(venv.unwrapped, "config") else venv.config)
    state, start = None, np.array([True, True])
    for _ in range(4):
        acts, state = agent.predict(obs, state, start)
        start = np.array([False, False])
        assert venv.action_space.contains(np.asarray(acts, dtype=venv.action_space.dtype))
        obs, r, term, trunc, info = venv.step(acts)
    venv.close()


@pytest.mark.parametrize("name", list(TASK_CARDS))
def test_every_task_passes_the_official_checkers(name):
    import warnings

    from gymnasium.utils.env_checker import check_env as gym_check_env
    from pettingzoo.test import parallel_api_test, parallel_seed_test
    from stable_baselines3.common.env_checker import check_env as sb3_check_env

    from tissue_env.envs.parallel_env import TherapyParallelEnv

    with warnings.catch_warnings():
        warnings.simplefilter("error")
        env_id = f"tissue_env/{TASK_CARDS[name].id}"
        gym_check_env(gym.make(env_id, render_mode="rgb_array", **QUICK).unwrapped, skip_render_check=False)
        sb3_check_env(TherapyEnv(preset(name, action="symmetric", **QUICK)), warn=True)
        for tumour in (False, True):
            parallel_api_test(TherapyParallelEnv(preset(name, **QUICK), tumour=tumour), num_cycles=10)
            parallel_seed_test(lambda tumour=tumour: TherapyParallelEnv(preset(name, **QUICK), tumour=tumour),
                               num_cycles=10)


# ------------------------------------------------------------------ fidelity
def test_fidelity_levels_set_dt_and_resets_and_stay_reproducible():
    from tissue_env.envs.config import FIDELITY

    ref, fast = preset("toxicity"), preset("toxicity", fidelity="fast")
    assert fast.dt == 2 * ref.dt and fast.relax == "template" and ref.relax == "lloyd"
    assert preset("toxicity", fidelity="fast", dt=0.005).dt == 0.005          # explicit fields win
    with pytest.raises(ValueError, match="fidelity"):
        preset("toxicity", fidelity="turbo")
    assert set(FIDELITY) >= {"reference", "fast", "faster"}
    assert preset("toxicity", fidelity="faster").dt == 2.5 * ref.dt
    assert preset("toxicity", fidelity="faster").dt_warmup == pytest.approx(fast.dt_warmup)   # the same warm-up
    env = gym.make("tissue_env/TherapyToxicity-v0", fidelity="fast")
    a, _ = env.reset(seed=7)
    pa = env.unwrapped.core.tissue.positions.copy()
    first = [env.step(np.array([0.5], np.float32))[0] for _ in range(3)]
    b, _ = env.reset(seed=7)   # the episode stepped a copy: the kept template is untouched
    assert np.array_equal(a, b) and np.array_equal(pa, env.unwrapped.core.tissue.positions)
    again = [env.step(np.array([0.5], np.float32))[0] for _ in range(3)]
    assert all(np.array_equal(x, y) for x, y in zip(first, again))
    env.reset(seed=8)
    assert not np.array_equal(pa, env.unwrapped.core.tissue.positions)
    env.reset(seed=7)
    other = gym.make("tissue_env/TherapyToxicity-v0")
    other.reset(seed=7)
    assert env.unwrapped.core.patient.as_dict() == other.unwrapped.core.patient.as_dict()   # the same patient


@pytest.mark.slow
def test_every_fidelity_level_agrees_with_the_reference_on_the_toxicity_task():
    """As python -m studies.tasks.fidelity compares them: on validation patients (a fidelity level is a choice),
    each level against the reference fidelity paired seed by seed (the same patients), 99 % t interval."""
    from tissue_env.envs.config import FIDELITY
    from tissue_env.evaluation import VALID_SEEDS

    seeds = list(VALID_SEEDS[:24])
    pol = lambda c: reference_policy("tissue_env/TherapyToxicity-v0", c)  # noqa: E731
    recs = {lv: evaluate(pol, "tissue_env/TherapyToxicity-v0", seeds, overrides={"fidelity": lv}, workers=2)
            for lv in FIDELITY}
    for lv in FIDELITY:
        d = paired(recs[lv], recs["reference"], level=0.99)
        assert d.lo <= 0 <= d.hi, (lv, str(d))
        assert [r["variant"] for r in recs[lv]] == [r["variant"] for r in recs["reference"]]  # same patients


def test_a_step_the_substep_budget_refuses_ends_the_episode_as_collapse(monkeypatch):
    # issue 33, point 3: a tissue stiffened past the substep bound is a collapse of the tissue (a task outcome,
    # charged as a failure), no longer a truncation as "error" (tests/test_stiffening.py)
    env = TherapyEnv(preset(**QUICK))
    env.reset(seed=0)

    def refuse(*a, **k):
        raise WorkBudgetError("dt = 0.01 needs k = 1123 substeps per step ... above the work budget "
                              "max_substeps = 1000")

    monkeypatch.setattr(env.core.tissue, "step", refuse)
    obs, r, term, trunc, info = env.step(np.zeros(2, np.float32))
    assert term and not trunc and info["reason"] == "collapse" and "max_substeps" in env.core.collapse_detail
    assert np.all(np.isfinite(obs))
    assert r <= -env.config.failure_rate * (env.config.horizon - 1) + 1e-9   # charged like a failure

    env.reset(seed=1)

    def bug(*a, **k):   # any other ValueError is a programming error: it must reach the caller, not end an episode
        raise ValueError("not the budget")

    monkeypatch.setattr(env.core.tissue, "step", bug)
    with pytest.raises(ValueError, match="not the budget"):
        env.step(np.zeros(2, np.float32))
