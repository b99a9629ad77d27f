"""The benchmark's training runs (tissue_env.training.zoo): what a run saves is what the leaderboard loads."""
import json

import numpy as np
import pytest
import stable_baselines3  # noqa: F401  ([test] installs it: a broken install fails here, not skips)

from agents import NormalizedObservations, load_sb3
from tissue_env import evaluation as bench
from tissue_env.envs import env_id
from tissue_env.training import zoo


def test_a_normalized_run_saves_its_statistics_and_the_loaded_agent_applies_them(tmp_path, monkeypatch):
    monkeypatch.setattr(zoo, "CURVE_SEEDS", 2)
    monkeypatch.setattr(zoo, "CURVE_POINTS", 1)
    monkeypatch.setattr(zoo, "HYPER", {**zoo.HYPER, "PPO": dict(zoo.HYPER["PPO"], n_steps=32, batch_size=64,
                                                                    n_epochs=1)})
    zoo.train_one({"task": "toxicity", "algo": "PPO-norm", "label": "PPO-norm", "timesteps": 256,
                   "out": str(tmp_path)}, 0)
    d = tmp_path / "toxicity" / "PPO-norm_s0"
    meta = json.loads((d / "final.json").read_text())
    tid = env_id("toxicity")
    import gymnasium as gym

    env = gym.make(tid)
    dim = env.observation_space.shape[0]
    st = meta["obs_norm"]
    assert len(st["mean"]) == dim and len(st["var"]) == dim
    assert np.all(np.asarray(st["var"]) > 0) and np.any(np.abs(np.asarray(st["mean"])) > 1e-3)
    assert len(meta["curve"]) == 1 and np.isfinite(meta["curve"][0]["mean"])
    assert not list(d.glob("checkpoints/*"))
    assert meta["curve_split"] == "valid" and meta["curve_seeds"] == [bench.VALID_SEEDS[0], bench.VALID_SEEDS[1]]
    assert meta["torch_threads"] == 1 and meta["patients"] == "train"

    agent = load_sb3(d / "final.zip", env=tid)
    assert isinstance(agent, NormalizedObservations)
    obs = np.stack([env.reset(seed=s)[0] for s in range(5)])
    mine, _ = agent.predict(obs, deterministic=True)
    z = np.clip((obs - np.asarray(st["mean"])) / np.sqrt(np.asarray(st["var"]) + st["epsilon"]), -st["clip_obs"],
                st["clip_obs"]).astype(np.float32)
    theirs, _ = agent.model.predict(z, deterministic=True)
    np.testing.assert_array_equal(mine, theirs)

    with pytest.raises(ValueError, match="obs_norm"):
        NormalizedObservations(agent.model, mean=st["mean"][:-1], var=st["var"][:-1])


def test_the_default_plan_trains_exactly_the_models_the_leaderboard_shows():
    """``benchmark_therapies.py --train`` regenerates the leaderboard from one command: its training plan must
    be every model in models/zoo (each with its final.json), no more and no fewer."""
    from pathlib import Path

    root = Path(__file__).resolve().parents[1] / "models" / "zoo"
    have = set()
    for meta in root.glob("*/*/final.json"):
        m = json.loads(meta.read_text())
        have.add(f"{m['task']}-{m.get('label', m['algo'])}-s{m['seed']}")
    assert len(have) >= 40
    planned = {r.key for r in zoo.plan(list(zoo.TASKS), zoo.DEFAULT_ALGOS.split(","), [0, 1, 2], 1.0, root)}
    long = {r.key for r in zoo.long_runs(list(zoo.TASKS), zoo.LONG_SEEDS, root,
                                         root.parents[1] / zoo.FAMILY_CHOICE)}
    assert planned <= have and have <= planned | long   # long runs land seed by seed (resumable across sessions)


def _tiny(monkeypatch):
    monkeypatch.setattr(zoo, "CURVE_SEEDS", 2)
    monkeypatch.setattr(zoo, "HYPER", {**zoo.HYPER, "PPO": dict(zoo.HYPER["PPO"], n_steps=32, batch_size=64,
                                                                    n_epochs=1)})


def _killed_after_first_point(monkeypatch, cfg, at_kill=lambda model: None):
    """Train ``cfg`` (seed 0) until its first curve point is saved, then kill it; returns the real
    ``ZooRun.point`` (still patched out: the caller restores it as it needs)."""
    real = zoo.ZooRun.point

    def dies_after_first(self, model):
        real(self, model)
        at_kill(model)
        raise RuntimeError("killed")

    monkeypatch.setattr(zoo.ZooRun, "point", dies_after_first)
    with pytest.raises(RuntimeError, match="killed"):
        zoo.train_one(cfg, 0)
    return real


def test_a_stopped_run_continues_from_its_last_checkpoint(tmp_path, monkeypatch):
    """A run killed after its first curve point resumes from that checkpoint: the point is not measured
    again, the step counter carries on, and the run ends with the whole curve (both points), the best
    checkpoint as final.zip."""
    _tiny(monkeypatch)
    cfg = {"task": "toxicity", "algo": "PPO", "label": "PPO", "timesteps": 512, "every": 256, "out": str(tmp_path)}
    real = _killed_after_first_point(monkeypatch, cfg)
    d = tmp_path / "toxicity" / "PPO_s0"
    first = json.loads((d / "progress.json").read_text())["curve"]
    assert [c["steps"] for c in first] == [256] and (d / "checkpoints" / "m_256.zip").exists()
    assert not (d / "final.json").exists()

    calls = []
    monkeypatch.setattr(zoo.ZooRun, "point", lambda self, model: (calls.append(model.num_timesteps),
                                                                  real(self, model)))
    zoo.train_one(cfg, 0)
    meta = json.loads((d / "final.json").read_text())
    assert calls == [512]                       # the first point was not trained or measured again
    assert [c["steps"] for c in meta["curve"]] == [256, 512] and meta["curve"][0] == first[0]
    assert meta["timesteps"] == 512
    assert meta["resumes"] == [{"steps": 256}]   # on-policy: nothing else to bring back
    best = max(meta["curve"], key=lambda c: c["mean"])
    assert meta["selected"]["steps"] == best["steps"]


@pytest.mark.parametrize("buffer_kept", [True, False])
def test_a_resumed_off_policy_run_says_whether_its_replay_buffer_came_back(tmp_path, monkeypatch, buffer_kept):
    """The replay buffer is not committed with a checkpoint (large), so a SAC run resumed on a fresh machine
    starts it empty: final.json's ``resumes`` says so, and with the buffer kept the resumed model has it."""
    monkeypatch.setattr(zoo, "CURVE_SEEDS", 2)
    monkeypatch.setattr(zoo, "HYPER", {**zoo.HYPER, "SAC": dict(zoo.HYPER["SAC"], learning_starts=32, batch_size=16,
                                                                    buffer_size=2000)})
    cfg = {"task": "toxicity", "algo": "SAC", "label": "SAC", "timesteps": 256, "every": 128, "out": str(tmp_path)}
    saved = []
    real = _killed_after_first_point(monkeypatch, cfg, lambda model: saved.append(model.replay_buffer.size()))
    ckpt = tmp_path / "toxicity" / "SAC_s0" / "checkpoints"
    if not buffer_kept:
        (ckpt / "replay_buffer_128.pkl").unlink()
    from stable_baselines3 import SAC

    loaded, real_load = [], SAC.load_replay_buffer

    def load(self, path, **kw):   # the buffer's rows before and after (SB3 counts rows per env)
        loaded.append(self.replay_buffer.size())
        real_load(self, path, **kw)
        loaded.append(self.replay_buffer.size())

    monkeypatch.setattr(SAC, "load_replay_buffer", load)
    monkeypatch.setattr(zoo.ZooRun, "point", real)
    zoo.train_one(cfg, 0)
    meta = json.loads((tmp_path / "toxicity" / "SAC_s0" / "final.json").read_text())
    assert meta["resumes"] == [{"steps": 128, "replay_buffer": buffer_kept}]
    assert saved[0] > 0 and loaded == ([0, saved[0]] if buffer_kept else [])


def test_the_stopping_rule_waits_for_the_minimum_and_a_flat_last_third():
    def pts(means, every=100):
        return [{"steps": every * (i + 1), "mean": m, "lo": m - 2.0, "hi": m + 2.0} for i, m in enumerate(means)]

    rising = pts([-100, -80, -60, -40, -20, 0])
    assert not zoo.flat(rising, min_steps=300)
    plateau = pts([-100, -50, -10, -9, -11, -10])   # the last third (steps > 400) within noise of the best before
    assert zoo.flat(plateau, min_steps=300)
    assert not zoo.flat(plateau, min_steps=700)    # never before the minimum
    assert not zoo.flat([], min_steps=0)


def test_long_runs_train_the_family_chosen_on_validation(tmp_path):
    choice = tmp_path / "family_choice.json"
    choice.write_text(json.dumps({"chosen": {"toxicity": "PPO-norm"}}))
    runs = zoo.long_runs(["toxicity"], [0, 1, 2, 3, 4], tmp_path, choice)
    assert [r.key for r in runs] == [f"toxicity-PPO-norm-long-s{s}" for s in range(5)]
    cfg = runs[0].config
    assert cfg["timesteps"] == zoo.LONG["max_steps"] >= 4 * cfg["min_steps"] and cfg["min_steps"] >= 500_000
    with pytest.raises(SystemExit, match="hidden"):
        zoo.long_runs(["hidden"], [0], tmp_path, choice)


def test_the_search_scores_trials_on_validation_and_resumes(tmp_path, monkeypatch):
    """tune_zoo: each trial is a zoo run whose objective is its best validation point; a second call with more
    trials trains only the new ones (the SQLite study persists), retries a trial a stopped search left running
    once, and draws new parameters rather than the first call's again."""
    import optuna  # [test] installs it: a broken install fails here, not skips

    from tissue_env.training import tune

    _tiny(monkeypatch)
    real = tune.space
    monkeypatch.setattr(tune, "space", lambda trial, fam: {**real(trial, fam), "n_steps": 32, "batch_size": 64,
                                                           "n_epochs": 1})
    args = ["--task", "toxicity", "--family", "PPO", "--budget", "128", "--valid", "2", "--out", str(tmp_path)]
    first = tune.main(args + ["--trials", "1"])
    assert [t["number"] for t in first["trials"]] == [0]
    curve = json.loads((tmp_path / "trials" / "toxicity-PPO-0" / "toxicity" / "PPO_s0" / "final.json").read_text())
    assert curve["curve_split"] == "valid"
    assert first["trials"][0]["value"] == pytest.approx(max(c["mean"] for c in curve["curve"]))
    # a trial left running by a stopped search (a killed process: its heartbeat stops) is trained again, once
    import time

    monkeypatch.setattr(tune, "HEARTBEAT_S", 1)
    monkeypatch.setattr(tune, "GRACE_S", 1)
    storage = tune.storage(tmp_path / "toxicity-PPO.db")
    study = optuna.load_study(study_name="toxicity-PPO", storage=storage)
    with pytest.warns(UserWarning, match="Heartbeat"):   # Optuna: heartbeats are meant for optimize(), as in tune
        stale = study.ask()
    real(stale, "PPO")
    storage.record_heartbeat(stale._trial_id)
    time.sleep(2 * tune.GRACE_S)
    second = tune.main(args + ["--trials", "2"])
    assert [t["number"] for t in second["trials"]] == [0, 2] and second["trials"][0] == first["trials"][0]
    assert second["trials"][1]["params"] == stale.params
    assert study.trials[stale.number].state == optuna.trial.TrialState.FAIL
    # a resumed search draws new parameters, not the first call's draws again, and no stale trial comes back
    third = tune.main(args + ["--trials", "3"])
    assert [t["number"] for t in third["trials"]] == [0, 2, 3]
    assert third["trials"][2]["params"] not in [t["params"] for t in third["trials"][:2]]
    assert third["best"]["hyper"]["policy_kwargs"]["net_arch"] in tune.ARCHS.values()
    # the zoo's own HYPER, trained and scored as a trial once, is what the best trial is compared with
    base = json.loads((tmp_path / "trials" / "toxicity-PPO-baseline" / "baseline.json").read_text())
    assert third["baseline"]["value"] == first["baseline"]["value"] == base["value"]
    assert third["baseline"]["hyper"] == zoo.HYPER["PPO"]
    assert third["best_minus_baseline"] == pytest.approx(third["best"]["value"] - base["value"])


def test_the_headline_shows_the_agent_chosen_on_validation_not_the_best_on_test():
    """The leaderboard's headline reports the protocol's agent (the ``-long`` runs of the family chosen on
    validation) even where a stated-budget algorithm did better on the test patients; a task without long
    runs falls back to the best on test and says so."""
    from studies.benchmark.leaderboard import headline

    def row(task, agent, mean):
        return {"task": task, "agent": agent, "mean": mean, "return": f"{mean:.1f}", "paired": "+1",
                "paired_lo": 1.0, "minus_reference": "-1"}

    base = [row(t, a, -100.0) for t in ("toxicity", "hidden") for a in ("no_therapy", "best_constant", "reference")]
    rows = base + [row("toxicity", "PPO-norm (mean of 3 seeds)", -3.6),
                   row("toxicity", "PPO-norm-long (mean of 5 seeds)", -4.5),
                   row("hidden", "PPO (mean of 3 seeds)", -50.0),
                   row("hidden", "SAC (mean of 3 seeds)", -40.0)]
    text = "\n".join(headline(rows, ["toxicity", "hidden"]))
    tox = next(line for line in text.splitlines() if "TherapyToxicity" in line)
    hid = next(line for line in text.splitlines() if "TherapyHidden" in line)
    assert "PPO-norm-long (5 seeds) -4.5" in tox and "-3.6" not in tox
    assert "SAC (3 seeds; chosen on test) -40.0" in hid


def test_the_leaderboard_splits_the_biopsy_task_by_the_hidden_phenotype():
    """A policy that cures every a0 patient and no p0 patient must show it per variant; tasks whose
    episodes all carry one variant get no such table."""
    from studies.benchmark.leaderboard import by_variant

    def rec(v, outcome, ret):
        return {"variant": v, "outcome": outcome, "return": ret, "dose": 10.0}

    per = {"reference": [rec("a0", "extinct", -2.0), rec("p0", "extinct", -4.0)],
           "PPO-norm-long (mean of 2 seeds)": [rec("a0", "extinct", -1.0), rec("p0", "horizon", -50.0)] * 2,
           "PPO-norm-long_s0": [rec("a0", "extinct", -1.0), rec("p0", "horizon", -50.0)]}
    text = "\n".join(by_variant(per, list(per)))
    row = next(line for line in text.splitlines() if line.startswith("| PPO-norm-long (mean"))
    assert "2/2 cured, -1.0" in row and "0/2 cured, -50.0" in row
    assert "PPO-norm-long_s0" not in text
    assert by_variant({"reference": [{"outcome": "extinct", "return": 1.0, "dose": 0.0}]}, ["reference"]) == []
    assert by_variant({"reference": [rec("m", "extinct", -1.0)] * 3}, ["reference"]) == []


def test_the_leaderboard_counts_toxicity_failures_and_the_return_without_them():
    """One toxicity failure among cures decides a mean; the table shows how many and what the rest scored,
    per single seed too; tasks without toxicity get no such table."""
    from studies.benchmark.leaderboard import toxicity_table

    def rec(outcome, ret, tox):
        return {"outcome": outcome, "return": ret, "toxicity_max": tox}

    per = {"PPO-norm-long_s2": [rec("extinct", -3.0, 0.9), rec("extinct", -5.0, 0.95), rec("toxicity", -140.0, 1.01)],
           "reference": [rec("extinct", -2.7, 0.9)] * 3}
    text = "\n".join(toxicity_table(per, list(per)))
    row = next(line for line in text.splitlines() if line.startswith("| PPO-norm-long_s2"))
    # peak toxicity: numpy's linear quantiles of 0.9, 0.95, 1.01
    assert "| 1/3 | -4.00 |" in row and row.rstrip(" |").endswith("0.950 / 0.998 / 1.009")
    assert "| reference | 0/3 | -2.70 | 0.900 / 0.900 / 0.900 |" in text
    assert toxicity_table({"reference": [rec("extinct", -1.0, 0.0)]}, ["reference"]) == []


def test_the_leaderboard_states_the_budget_every_seed_ran(tmp_path):
    """Long runs stop where their curves go flat, so seeds of one algorithm differ in env steps: the budget line
    gives the range, not the first seed's; equal budgets stay one number; SelfPlayPPO counts agent steps."""
    from studies.benchmark.leaderboard import budget_of

    def run(name, steps, wall, algo="SAC"):
        d = tmp_path / name
        d.mkdir()
        (d / "final.json").write_text(json.dumps({"timesteps": steps, "wall_s": wall, "algo": algo,
                                                  "train_fidelity": "faster"}))
        return d

    long = [run("a", 750000, 600.0), run("b", 500000, 300.0)]
    assert budget_of(long) == "500k-750k env steps (faster), 7.5 min each, 2 seeds"
    same = [run("c", 60416, 120.0), run("d", 60416, 240.0)]
    assert budget_of(same) == "60k env steps (faster), 3.0 min each, 2 seeds"
    assert budget_of([run("e", 120832, 60.0, "SelfPlayPPO")]).startswith("120k agent steps (2 per env step)")


def test_the_headline_says_which_stated_budget_models_predate_the_validation_split(tmp_path):
    """The sentence comes from the models' final.json, so it cannot go stale: it names the models whose curves
    scored test seeds, and says all chose on validation once none is left; long runs are not counted."""
    from studies.benchmark.leaderboard import models, split_note

    def run(task, name, **meta):
        d = tmp_path / task / name
        d.mkdir(parents=True)
        (d / "final.zip").write_bytes(b"")
        meta = {"task": task, "algo": "PPO", "label": name.rsplit("_s", 1)[0], **meta}
        (d / "final.json").write_text(json.dumps(meta))
        return d

    run("toxicity", "PPO_s0", curve_split="valid")
    old = run("hidden", "RecurrentPPO_s1")
    run("hidden", "PPO-norm-long_s0")
    note = split_note(models(tmp_path))
    assert note.startswith("1 of the 2 stated-budget models") and note.endswith("hidden/RecurrentPPO_s1.")
    retrained = {"task": "hidden", "algo": "PPO", "label": "RecurrentPPO", "curve_split": "valid"}
    (old / "final.json").write_text(json.dumps(retrained))
    assert split_note(models(tmp_path)).startswith("The 2 stated-budget models below chose their checkpoints on "
                                                   "validation patients")


def test_a_long_run_chooses_its_checkpoint_again_on_more_validation_patients(tmp_path, monkeypatch):
    """Two-stage choice (zoo.rescore): the curve's best k points are scored again on the rescore seeds, the best
    mean there becomes final.zip (the saved model scores exactly that), and final.json lists what was scored."""
    _tiny(monkeypatch)
    cfg = {"task": "toxicity", "algo": "PPO-norm", "label": "PPO-norm-long", "timesteps": 512, "every": 128,
           "rescore": 2, "rescore_seeds": 3, "out": str(tmp_path)}
    zoo.train_one(cfg, 0)
    d = tmp_path / "toxicity" / "PPO-norm-long_s0"
    meta = json.loads((d / "final.json").read_text())
    curve, sel = meta["curve"], meta["selected"]
    assert [c["steps"] for c in curve] == [128, 256, 384, 512]
    top = sorted(curve, key=lambda c: (-c["mean"], c["steps"]))[:2]
    assert [e["steps"] for e in sel["rescored"]] == [c["steps"] for c in top]
    assert [e["curve_mean"] for e in sel["rescored"]] == [c["mean"] for c in top]
    chosen = max(sel["rescored"], key=lambda e: (e["mean"], -e["steps"]))
    assert sel["steps"] == chosen["steps"] and sel["rescore_seeds"] == [bench.VALID_SEEDS[0], bench.VALID_SEEDS[2]]
    assert all(sum(e["outcomes"].values()) == 3 for e in sel["rescored"])
    agent = load_sb3(d / "final.zip", env=env_id("toxicity"))
    got = [r["return"] for r in bench.evaluate(agent, env_id("toxicity"), list(bench.VALID_SEEDS[:3]))]
    assert np.mean(got) == pytest.approx(chosen["mean"])
    assert not (d / "checkpoints").exists()


def test_the_leaderboard_fingerprints_each_model_so_a_retrained_one_is_evaluated_again(tmp_path):
    """leaderboard.runs puts the SHA-256 of final.zip in each trained run's config and the sweep matches on it
    (tissue_env.sweep's ``match``, tests/test_sweep.py): a retrained run does not inherit its old test result."""
    from pathlib import Path

    from studies.benchmark import leaderboard

    d = tmp_path / "models" / "toxicity" / "PPO-norm-long_s0"
    d.mkdir(parents=True)
    (d / "final.json").write_text(json.dumps({"task": "toxicity", "algo": "PPO-norm", "label": "PPO-norm-long"}))
    (d / "final.zip").write_bytes(b"first model")

    def sha():
        todo = leaderboard.runs(["toxicity"], 3, str(Path(__file__).resolve().parents[1] / "results"),
                                tmp_path / "models", False)   # the shipped best constants
        return [r.config["model_sha"] for r in todo if "model" in r.config]

    first = sha()
    assert len(first) == 1 and len(first[0]) == 16
    (d / "final.zip").write_bytes(b"retrained model")
    assert sha() != first


def test_the_leaderboard_shows_what_the_second_stage_of_the_checkpoint_choice_changed(tmp_path):
    """checkpoint_choice: per long run, the curve's best point, that point on all validation seeds and the one
    chosen there, with failures counted as the leaderboard counts them; a run chosen by the curve alone says so."""
    from studies.benchmark.leaderboard import checkpoint_choice

    curve = [{"steps": 25000, "mean": -4.0}, {"steps": 50000, "mean": -3.0}, {"steps": 75000, "mean": -3.5}]
    new, old = tmp_path / "PPO-norm-long_s0", tmp_path / "PPO-norm-long_s1"
    new.mkdir()
    old.mkdir()
    (new / "final.json").write_text(json.dumps({"curve": curve, "selected": {
        "steps": 75000, "rescore_seeds": [50000, 50099], "rescored": [
            {"steps": 50000, "curve_mean": -3.0, "mean": -5.8, "outcomes": {"extinct": 98, "toxicity": 2}},
            {"steps": 75000, "curve_mean": -3.5, "mean": -3.4, "outcomes": {"extinct": 99, "horizon": 1}}]}}))
    (old / "final.json").write_text(json.dumps({"curve": curve, "selected": {"steps": 50000}}))
    text = "\n".join(checkpoint_choice([new, old]))
    row = next(line for line in text.splitlines() if line.startswith("| PPO-norm-long_s0"))
    assert "50k (-3.00)" in row and "50k: -5.80, 2 failed" in row and "75k: -3.40, 0 failed" in row
    assert "2 points on 100 validation seeds" in row
    assert "the curve alone" in next(line for line in text.splitlines() if line.startswith("| PPO-norm-long_s1"))
    assert checkpoint_choice([]) == []


def test_a_run_trained_before_the_validation_split_is_trained_again(tmp_path, monkeypatch):
    """A stated-budget run's stored result without ``curve_split: valid`` (its curve and checkpoint were scored
    on test seeds) is set aside and the run trained again; a result of the validation protocol is kept."""
    from tissue_env.sweep import ResultFileWarning

    runs = tmp_path / "state" / "records"
    runs.mkdir(parents=True)
    old = {"task": "toxicity", "algo": "PPO", "timesteps": 60000, "out": str(tmp_path)}   # a pre-split config
    kept = {"algo": "PPO", "task": "toxicity", "timesteps": 1, "wall_s": 0.0,
            "curve": [{"steps": 1, "mean": 0.0, "lo": 0.0, "hi": 0.0}]}
    for s, cfg in ((0, old), (1, old | {"label": "PPO", "timesteps": zoo.BUDGET["PPO"], "curve_split": "valid"})):
        (runs / f"toxicity-PPO-s{s}.json").write_text(json.dumps(
            {"ok": True, "key": f"toxicity-PPO-s{s}", "seed": s, "config": cfg, "result": kept | {"seed": s}}))
    trained = []

    def fake(config, seed):
        trained.append((config["label"], seed, config["curve_split"]))
        return kept | {"seed": seed}

    monkeypatch.setattr(zoo, "train_one", fake)
    with pytest.warns(ResultFileWarning, match="curve_split"):
        res = zoo.main(["--tasks", "toxicity", "--algos", "PPO", "--seeds", "0,1", "--out", str(tmp_path),
                        "--state", str(tmp_path / "state"), "--workers", "1"])
    assert ("PPO", 0, "valid") in trained and ("PPO", 1, "valid") not in trained   # the kept one is not retrained
    assert all(split == "valid" for *_, split in trained)   # every stated-budget run (PPOx4 too) carries the key
    assert res["toxicity-PPO-s0"]["config"]["curve_split"] == "valid"
    assert list(runs.glob("toxicity-PPO-s0.json.bad-*"))


# ------------------------------------------------------------------ issue 33, point 2: runs that resume
def _tinier(monkeypatch):
    _tiny(monkeypatch)
    monkeypatch.setattr(zoo, "HYPER", {**zoo.HYPER, "SAC": dict(zoo.HYPER["SAC"], learning_starts=32, batch_size=16,
                                                                    buffer_size=2000)})


class _Killed(BaseException):
    """The process is gone (raised in the middle of a write, which then never completes nor cleans up)."""


def _kill_at_write(monkeypatch, k):
    """Patch tissue_env._files.atomic_path so that its ``k``-th write stops half-way: the temporary file holds
    half of what the writer wrote and is never renamed nor removed, as after a SIGKILL.  Returns the count."""
    import contextlib

    from tissue_env import _files

    count = [0]
    real = _files.atomic_path

    @contextlib.contextmanager
    def dying(path):
        count[0] += 1
        if count[0] != k:
            with real(path) as tmp:
                yield tmp
            return
        from pathlib import Path

        tmp = _files._tmp_name(Path(path))
        yield tmp
        if tmp.exists():
            data = tmp.read_bytes()
            tmp.write_bytes(data[:len(data) // 2])
        raise _Killed(f"killed writing {path}")

    monkeypatch.setattr(_files, "atomic_path", dying)
    return count


@pytest.mark.parametrize("algo", ["PPO-norm", "SAC"])
def test_a_run_killed_at_any_write_resumes_and_finishes(tmp_path, monkeypatch, algo):
    """Every write of a run (checkpoints, statistics, replay buffers, progress.json, last.zip, final.zip,
    vecnormalize.pkl, final.json), and the removal of the checkpoints at the end, killed half-way; the same
    call again finishes the run with its whole curve, no temporary file left, and a model that loads."""
    import shutil as _shutil

    from tissue_env import _files

    _tinier(monkeypatch)
    cfg = {"task": "toxicity", "algo": algo, "label": algo, "timesteps": 256, "every": 128}
    apart = algo == "SAC"   # SAC's unfinished state in a folder of its own (the zoo's --state), PPO-norm's in out

    def where(name):
        return {"out": str(tmp_path / name)} | ({"state": str(tmp_path / f"{name}-state")} if apart else {})

    real, real_rmtree = _files.atomic_path, _shutil.rmtree   # zoo.shutil is shutil: keep the function itself
    writes = _kill_at_write(monkeypatch, 0)
    zoo.train_one(dict(cfg, **where("clean")), 0)
    n = writes[0]
    assert n == (10 if algo == "PPO-norm" else 9)
    for k in range(1, n + 2):   # n + 1: killed while the checkpoints are removed, after final.json
        out = tmp_path / f"k{k}"
        if k <= n:
            _kill_at_write(monkeypatch, k)
            ctx = pytest.raises(_Killed)
        else:
            monkeypatch.setattr(_files, "atomic_path", real)
            monkeypatch.setattr(zoo.shutil, "rmtree", lambda *a, **kw: (_ for _ in ()).throw(_Killed("rmtree")))
            ctx = pytest.raises(_Killed)
        with ctx:
            zoo.train_one(dict(cfg, **where(out.name)), 0)
        monkeypatch.setattr(_files, "atomic_path", real)
        monkeypatch.setattr(zoo.shutil, "rmtree", real_rmtree)
        res = zoo.train_one(dict(cfg, **where(out.name)), 0)
        d = out / "toxicity" / f"{algo}_s0"
        meta = json.loads((d / "final.json").read_text())
        assert [c["steps"] for c in meta["curve"]] == [128, 256] == [c["steps"] for c in res["curve"]], k
        assert not (d / "checkpoints").exists() and not (d / "progress.json").exists(), k
        assert not [p.name for p in d.rglob(".*tmp*")], k
        assert not apart or list((tmp_path / f"{out.name}-state").iterdir()) == [], k   # no state left
        load_sb3(d / "final.zip", env=env_id("toxicity"))


def _two_points_then_killed(monkeypatch, cfg):
    real = zoo.ZooRun.point
    seen = []

    def dies_after_second(self, model):
        real(self, model)
        seen.append(model.num_timesteps)
        if len(seen) == 2:
            raise RuntimeError("killed")

    monkeypatch.setattr(zoo.ZooRun, "point", dies_after_second)
    with pytest.raises(RuntimeError, match="killed"):
        zoo.train_one(cfg, 0)
    monkeypatch.setattr(zoo.ZooRun, "point", real)


def test_a_corrupt_checkpoint_falls_back_to_the_one_before_naming_the_file(tmp_path, monkeypatch):
    _tinier(monkeypatch)
    cfg = {"task": "toxicity", "algo": "PPO-norm", "label": "PPO-norm", "timesteps": 384, "every": 128,
           "out": str(tmp_path)}
    d = tmp_path / "toxicity" / "PPO-norm_s0"
    for broken, data in (("m_256.zip", b"PK\x03\x04 truncated"), ("m_256_vecnormalize.pkl", b"\x80\x04")):
        _two_points_then_killed(monkeypatch, cfg)
        (d / "checkpoints" / broken).write_bytes(data)
        with pytest.warns(zoo.ZooRunWarning, match=rf"{broken}: cannot resume from it"):
            zoo.train_one(cfg, 0)
        meta = json.loads((d / "final.json").read_text())
        assert [c["steps"] for c in meta["curve"]] == [128, 256, 384]
        assert meta["resumes"][-1] == {"steps": 128}
        (d / "final.json").unlink()


@pytest.mark.parametrize("progress", ["{", "[]", '{"curve": [{"steps": "x"}]}', None])
def test_a_corrupt_or_orphaned_progress_file_restarts_the_run_with_a_warning(tmp_path, monkeypatch, progress):
    """A progress.json that does not parse, or one whose checkpoints/ is gone, starts the run again (no
    JSONDecodeError, KeyError or FileNotFoundError on every rerun)."""
    import shutil

    _tinier(monkeypatch)
    cfg = {"task": "toxicity", "algo": "PPO", "label": "PPO", "timesteps": 256, "every": 128, "out": str(tmp_path)}
    _killed_after_first_point(monkeypatch, cfg)
    monkeypatch.undo()
    _tinier(monkeypatch)
    d = tmp_path / "toxicity" / "PPO_s0"
    if progress is None:
        shutil.rmtree(d / "checkpoints")
    else:
        (d / "progress.json").write_text(progress)
    with pytest.warns(zoo.ZooRunWarning, match=r"progress\.json .*the run starts again from step 0"):
        zoo.train_one(cfg, 0)
    meta = json.loads((d / "final.json").read_text())
    assert [c["steps"] for c in meta["curve"]] == [128, 256] and meta["resumes"] == []


def test_a_finished_run_whose_result_file_broke_is_read_back_not_failed(tmp_path, monkeypatch):
    """The issue's reproduction: a finished zoo run, its sweep result overwritten with '{', the same command
    again: the result is set aside and the run's final.json read back (it was a FileNotFoundError)."""
    from tissue_env.sweep import ResultFileWarning

    _tinier(monkeypatch)
    args = ["--tasks", "toxicity", "--algos", "SAC", "--seeds", "0", "--scale", "0.01", "--workers", "1", "--out",
            str(tmp_path / "m"), "--state", str(tmp_path / "state")]
    first = zoo.main(args)
    key = "toxicity-SACx0.01-s0"
    assert first[key]["ok"]
    # the model is in --out; its checkpoints lived in --state, and a finished run leaves no state behind
    assert {p.name for p in (tmp_path / "m" / "toxicity" / "SACx0.01_s0").iterdir()} >= {"final.zip", "final.json"}
    assert not (tmp_path / "m" / "toxicity" / "SACx0.01_s0" / "checkpoints").exists()
    assert [p.name for p in (tmp_path / "state").iterdir()] == ["records"]
    (tmp_path / "state" / "records" / f"{key}.json").write_text("{")
    trained = []
    real = zoo.ZooRun.point
    monkeypatch.setattr(zoo.ZooRun, "point", lambda self, m: (trained.append(1), real(self, m)))
    with pytest.warns(ResultFileWarning, match="not valid JSON"):
        again = zoo.main(args)
    assert again[key]["ok"] and again[key]["result"]["curve"] == first[key]["result"]["curve"] and not trained


def _hold_lock(folder):
    """A second process holding the folder's lock (until its stdin closes)."""
    import subprocess
    import sys

    code = ("import sys; from tissue_env._files import folder_lock\n"
            f"with folder_lock({str(folder)!r}):\n    print('held', flush=True); sys.stdin.read()")
    p = subprocess.Popen([sys.executable, "-c", code], stdin=subprocess.PIPE, stdout=subprocess.PIPE, text=True)
    assert p.stdout.readline().strip() == "held"
    return p


def test_a_second_process_on_a_run_folder_or_the_zoos_out_is_refused(tmp_path, monkeypatch):
    from tissue_env._files import FolderLockedError

    _tinier(monkeypatch)
    cfg = {"task": "toxicity", "algo": "PPO", "label": "PPO", "timesteps": 128, "every": 128, "out": str(tmp_path)}
    run = tmp_path / "toxicity" / "PPO_s0"
    p = _hold_lock(run)
    try:
        with pytest.raises(FolderLockedError, match=r"PPO_s0: the zoo run is in use by another process"):
            zoo.train_one(cfg, 0)
    finally:
        p.communicate("")
    p = _hold_lock(tmp_path / "z")
    try:
        with pytest.raises(FolderLockedError, match=r"z: the zoo's --out .* is in use by another process"):
            zoo.main(["--tasks", "toxicity", "--algos", "PPO", "--seeds", "0", "--out", str(tmp_path / "z"),
                      "--state", str(tmp_path / "zs")])
        assert not (tmp_path / "zs" / "records").exists()
    finally:
        p.communicate("")
    zoo.train_one(cfg, 0)   # free again


def test_a_progress_file_with_a_huge_wall_time_restarts_the_run(tmp_path):
    """A JSON integer too large for a float (wall_s of 400 digits) is a malformed progress.json: the run warns
    naming the file and starts again, instead of raising OverflowError."""
    out = tmp_path / "run"
    (out / "checkpoints").mkdir(parents=True)
    (out / "checkpoints" / "m_100.zip").write_bytes(b"x")
    (out / "progress.json").write_text('{"curve": [{"steps": 100, "mean": 1.0, "lo": 0.0, "hi": 2.0}], '
                                      '"wall_s": ' + "9" * 400 + ', "resumes": []}')
    with pytest.warns(zoo.ZooRunWarning, match="progress.json is unreadable or malformed"):
        run = zoo.ZooRun(out, None, "x", [0], False)
    assert run.curve == [] and run.wall == 0.0


def test_the_self_play_run_trains_and_scores_its_clinician(tmp_path, monkeypatch):
    """SelfPlayPPO (tissue_env.training.selfplay): a tiny run writes final.zip and final.json with a curve of
    its clinician on the plain resistance task, on validation patients."""
    monkeypatch.setattr(zoo, "CURVE_SEEDS", 1)
    monkeypatch.setattr(zoo, "CURVE_POINTS", 1)
    monkeypatch.setattr(zoo, "HYPER", {**zoo.HYPER, "SelfPlayPPO": dict(zoo.HYPER["SelfPlayPPO"], n_steps=32,
                                                                          batch_size=32, n_epochs=1)})
    res = zoo.train_one({"task": "resistance", "algo": "SelfPlayPPO", "timesteps": 128, "out": str(tmp_path)}, 0)
    d = tmp_path / "resistance" / "SelfPlayPPO_s0"
    meta = json.loads((d / "final.json").read_text())
    assert (d / "final.zip").is_file() and not (d / "checkpoints").exists()
    assert res["timesteps"] == meta["timesteps"] == 128 and [c["steps"] for c in meta["curve"]] == [128]
    assert meta["curve_split"] == "valid" and meta["curve_seeds"] == [zoo.VALID_SEEDS[0]] * 2
