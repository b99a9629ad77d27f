"""Residual agents on the reference: a zero correction is the reference itself (the same episode), the
correction reaches every dose, bad actions are refused before the env moves, and a residual run scores the
reference before training, chooses on validation patients only and reloads as the agent it scored."""
from __future__ import annotations

import json

import numpy as np
import pytest

from agents import reference_policy
from agents.residual import ResidualAgent, ResidualEnv, combine, load_residual, reference_base
from tissue_env import evaluation as bench
from tissue_env.envs import env_id
from tissue_env.envs.therapy_env import make_registered

TOX = env_id("toxicity")


class Zero:
    """A policy that always outputs the zero correction."""

    def __init__(self, k):
        self.k = k

    def predict(self, obs, state=None, episode_start=None, deterministic=True):
        return np.zeros(self.k, np.float32), None


@pytest.mark.parametrize("task", ["toxicity", "hidden"])
def test_a_zero_correction_gives_the_reference_episode(task):
    tid = env_id(task)
    seeds = list(bench.VALID_SEEDS[:2])
    ref = bench.evaluate(lambda cfg: reference_policy(tid, cfg), tid, seeds, overrides={"fidelity": "faster"})
    k = len(make_registered(tid).unwrapped.config.therapies)
    res = bench.evaluate(lambda cfg: ResidualAgent(cfg, Zero(k), reference_base(tid)), tid, seeds,
                         overrides={"fidelity": "faster"})
    assert [(r["return"], r["steps"], r["dose"]) for r in res] == [(r["return"], r["steps"], r["dose"]) for r in ref]


def test_the_residual_env_appends_the_reference_doses_and_reaches_every_dose():
    env = ResidualEnv(make_registered(TOX, fidelity="faster"), reference_base(TOX))
    obs, _ = env.reset(seed=3)
    inner = make_registered(TOX).observation_space.shape[0]
    assert obs.shape == (inner + 1,) and env.observation_space.contains(obs)
    ref = reference_policy(TOX, env.unwrapped.config)
    assert obs[-1] == pytest.approx(ref.doses(obs[:-1].astype(np.float64))[0])
    _, _, _, _, info = env.step(np.array([1.0], np.float32))
    assert info["doses_given"][0] == 1.0
    _, _, _, _, info = env.step(np.array([-1.0], np.float32))
    assert info["doses_given"][0] == 0.0
    assert combine(np.array([0.4]), np.array([0.25]), 0.5)[0] == pytest.approx(0.525)


def test_a_bad_correction_or_scale_is_refused_naming_it_before_the_env_moves():
    env = ResidualEnv(make_registered(TOX, fidelity="faster"), reference_base(TOX))
    env.reset(seed=3)
    t = env.unwrapped.core.t
    with pytest.raises(ValueError, match="residual action"):
        env.step(np.array([np.nan], np.float32))
    with pytest.raises(ValueError, match="residual action"):
        env.step(np.array([0.1, 0.2], np.float32))
    assert env.unwrapped.core.t == t
    for bad in (0.0, 1.5, float("nan"), True):
        with pytest.raises(ValueError, match="scale"):
            ResidualEnv(make_registered(TOX), reference_base(TOX), scale=bad)


def test_a_residual_run_scores_the_reference_first_chooses_on_validation_and_reloads(tmp_path, monkeypatch):
    from studies.benchmark import residual
    from tissue_env.training import zoo

    monkeypatch.setattr(zoo, "CURVE_SEEDS", 2)
    hyper = dict(residual.hyper(), n_steps=32, batch_size=64, n_epochs=1)
    cfg = {"task": "toxicity", "algo": "PPO-norm", "label": residual.LABEL, "timesteps": 256, "every": 128,
           "rescore": 2, "rescore_seeds": 3, "hyper": hyper, "scale": 1.0, "out": str(tmp_path / "m"),
           "state": str(tmp_path / "s")}
    got = residual.train_one(cfg, 0)
    d = tmp_path / "m" / "toxicity" / f"{residual.LABEL}_s0"
    meta = json.loads((d / "final.json").read_text())
    assert [c["steps"] for c in meta["curve"]] == [0, 128, 256] == [c["steps"] for c in got["curve"]]
    ref = bench.evaluate(lambda c: reference_policy(TOX, c), TOX, list(bench.VALID_SEEDS[:2]))
    # the untrained correction (~0.01 in dose) scores as the reference does, up to that nudge
    assert meta["curve"][0]["mean"] == pytest.approx(np.mean([r["return"] for r in ref]), abs=0.5)
    sel = meta["selected"]
    assert sel["rescore_seeds"] == [bench.VALID_SEEDS[0], bench.VALID_SEEDS[2]]
    assert meta["residual"] == {"base": "reference", "task": TOX, "options": {}, "scale": 1.0}
    agent = load_residual(d)
    recs = bench.evaluate(agent, TOX, list(bench.VALID_SEEDS[:3]))
    chosen = next(e for e in sel["rescored"] if e["steps"] == sel["steps"])
    assert np.mean([r["return"] for r in recs]) == pytest.approx(chosen["mean"])
    stamp = (d / "final.json").stat().st_mtime_ns
    again = residual.train_one(cfg, 0)                                   # finished: read back, not retrained
    assert again["curve"] == got["curve"] and (d / "final.json").stat().st_mtime_ns == stamp


def test_a_zero_init_run_starts_at_the_reference_exactly(tmp_path, monkeypatch):
    """With ``zero_init`` the curve's first point is the reference's own validation mean, bit for bit; without it
    the untrained correction is not zero."""
    from stable_baselines3 import PPO

    from agents.residual import zero_correction
    from studies.benchmark import residual
    from tissue_env.training import zoo

    monkeypatch.setattr(zoo, "CURVE_SEEDS", 2)
    hyper = dict(residual.hyper(), n_steps=32, batch_size=64, n_epochs=1)
    cfg = {"task": "toxicity", "algo": "PPO-norm", "label": residual.LABEL, "timesteps": 256, "every": 128,
           "rescore": 2, "rescore_seeds": 3, "hyper": hyper, "scale": 1.0, "out": str(tmp_path / "m"),
           "state": str(tmp_path / "s"), "zero_init": True}
    residual.train_one(cfg, 0)
    meta = json.loads((tmp_path / "m" / "toxicity" / f"{residual.LABEL}_s0" / "final.json").read_text())
    ref = bench.evaluate(lambda c: reference_policy(TOX, c), TOX, list(bench.VALID_SEEDS[:2]))
    assert meta["curve"][0]["mean"] == np.mean([r["return"] for r in ref])
    assert meta["residual"]["zero_init"] is True
    env = ResidualEnv(make_registered(TOX, fidelity="faster"), reference_base(TOX))
    obs, _ = env.reset(seed=3)
    model = PPO("MlpPolicy", env, seed=0, device="cpu")
    assert np.any(model.predict(obs, deterministic=True)[0] != 0.0)   # SB3's own start: a nudge
    zero_correction(model)
    assert np.all(model.predict(obs, deterministic=True)[0] == 0.0)
    with pytest.raises(ValueError, match="model"):
        zero_correction(object())


def test_the_checkpoint_choice_on_replicates_scores_every_patient_r_times(tmp_path, monkeypatch):
    """``rescore_replicates`` R: each rescored point is played R times per validation patient (replicates 0..R-1,
    the same luck for every point), the zero-init start scores the reference's own R-replicate mean bit for bit,
    and a finished run chosen on another R is not read back as finished."""
    from studies.benchmark import residual
    from tissue_env.training import zoo
    from tissue_env.training.zoo_run import _finished

    monkeypatch.setattr(zoo, "CURVE_SEEDS", 2)
    hyper = dict(residual.hyper(), n_steps=32, batch_size=64, n_epochs=1)
    cfg = {"task": "toxicity", "algo": "PPO-norm", "label": residual.LABEL, "timesteps": 128, "every": 128,
           "rescore": 2, "rescore_seeds": 3, "rescore_replicates": 2, "hyper": hyper, "scale": 1.0,
           "out": str(tmp_path / "m"), "state": str(tmp_path / "s"), "zero_init": True}
    residual.train_one(cfg, 0)
    d = tmp_path / "m" / "toxicity" / f"{residual.LABEL}_s0"
    meta = json.loads((d / "final.json").read_text())
    sel = meta["selected"]
    assert sel["rescore_replicates"] == 2 and "2 noise replicates" in sel["rule"]
    assert all(e["replicates"] == 2 and sum(e["outcomes"].values()) == 6 for e in sel["rescored"])
    ref = bench.evaluate(lambda c: reference_policy(TOX, c), TOX, list(bench.VALID_SEEDS[:3]), replicates=2)
    at0 = next(e for e in sel["rescored"] if e["steps"] == 0)
    assert at0["mean"] == pytest.approx(np.mean([r["return"] for r in ref]), rel=1e-12)
    one = bench.evaluate(lambda c: reference_policy(TOX, c), TOX, list(bench.VALID_SEEDS[:3]))
    assert at0["mean"] != pytest.approx(np.mean([r["return"] for r in one]), rel=1e-12)   # not one episode each
    spec = zoo._run_spec(cfg, 0)
    spec["want"]["residual"] = meta["residual"]
    assert _finished(d, cfg, 0, spec["want"], spec["norm"]) is not None
    assert _finished(d, dict(cfg, rescore_replicates=1), 0, spec["want"], spec["norm"]) is None
    assert _finished(d, {k: v for k, v in cfg.items() if k != "rescore_replicates"}, 0, spec["want"],
                     spec["norm"]) is None


def test_a_folder_without_a_residual_entry_is_refused_naming_the_file(tmp_path):
    (tmp_path / "final.zip").write_bytes(b"PK")
    (tmp_path / "final.json").write_text(json.dumps({"algo": "PPO"}))
    with pytest.raises(ValueError, match="final.json"):
        load_residual(tmp_path)
    with pytest.raises(ValueError, match="final.json and final.zip"):
        load_residual(tmp_path / "nothing")


def test_the_leaderboard_shows_the_residual_card_only_once_it_is_measured(tmp_path):
    from studies.benchmark import leaderboard

    assert leaderboard.report_residual(tmp_path) == []                  # not measured: no section
    (tmp_path / "residual.json").write_text(json.dumps({"command": "python -m studies.benchmark.residual",
                                                        "runs": {}}))
    assert leaderboard.report_residual(tmp_path) == []                  # trained, not yet on test patients
    card = {"command": "python -m studies.benchmark.residual --test 100", "runs": {},
            "table": {"head": ["task", "residual - reference"], "rows": [["hidden", "+1.0 [0.2, 1.8] **beats**"]]},
            "ceiling_table": {"head": ["task", "gap closed"], "rows": [["hidden", "0.45"]]}}
    (tmp_path / "residual.json").write_text(json.dumps(card))
    text = "\n".join(leaderboard.report_residual(tmp_path))
    assert "| hidden | +1.0 [0.2, 1.8] **beats** |" in text and "| hidden | 0.45 |" in text
    assert "--test 100" in text


def _fake_train(config, seed):
    return {"rescore_replicates": config.get("rescore_replicates"), "zero_init": config.get("zero_init")}


def test_a_residual_training_record_counts_only_for_the_same_run(tmp_path):
    """The study's training sweep reads a finished record back only when the run is the same: one trained
    without --zero-init or on another --rescore-replicates is trained again (its record set aside)."""
    from studies.benchmark import residual
    from tissue_env.sweep import ResultFileWarning, run_sweep

    plain = residual.parse_args(["--tasks", "toxicity", "--seeds", "0"])
    new = residual.parse_args(["--tasks", "toxicity", "--seeds", "0", "--zero-init", "--rescore-replicates", "4"])
    first = run_sweep(residual.train_runs(plain), _fake_train, tmp_path, match=residual.TRAIN_MATCH)
    again = run_sweep(residual.train_runs(plain), _fake_train, tmp_path, match=residual.TRAIN_MATCH)
    assert first == again
    with pytest.warns(ResultFileWarning, match="rescore_replicates"):
        got = run_sweep(residual.train_runs(new), _fake_train, tmp_path, match=residual.TRAIN_MATCH)
    (key,) = got
    assert got[key]["result"] == {"rescore_replicates": 4, "zero_init": True}
    assert (tmp_path / f"{key}.json.bad-0").exists()
    with pytest.raises(SystemExit):
        residual.parse_args(["--rescore-replicates", "0"])
