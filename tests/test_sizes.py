"""The therapy tasks at other lesion sizes (issue 34): a registered id per task and size, the task with only
n0 changed, its spaces those of the 100-cell task (every observation is per cell fraction), so one policy acts
at every size."""
from pathlib import Path

import gymnasium as gym
import numpy as np
import pytest

import tissue_env  # noqa: F401
from agents import reference_policy
from tissue_env.envs import SIZE_IDS, TASK_CARDS, TASK_SIZES, preset, preset_name, size_id
from tissue_env.envs.catalog import best_constant, task_name
from tissue_env.envs.therapy_env import make_registered


def test_every_task_has_a_registered_id_per_size():
    assert TASK_SIZES == (100, 400, 1600)
    for name, card in TASK_CARDS.items():
        assert size_id(name, 100) == f"tissue_env/{card.id}"
        for n in TASK_SIZES[1:]:
            sid = size_id(name, n)
            assert sid in gym.registry and SIZE_IDS[sid] == (name, n) and preset_name(sid) == name
            assert task_name(sid) == name and best_constant(sid) == best_constant(name)   # the transferred dose
            cfg = preset(sid)
            base = preset(name)
            assert cfg.n0 == n and cfg == preset(name, n0=n)   # only n0 differs
            assert cfg.horizon == base.horizon and cfg.therapies == base.therapies
    with pytest.raises(ValueError, match="n0 = 300 is invalid; allowed: \\[100, 400, 1600\\]"):
        size_id("toxicity", 300)
    with pytest.raises(ValueError, match="task = 'nope' is invalid"):
        size_id("nope", 400)


@pytest.mark.parametrize("task", list(TASK_CARDS))
def test_a_policy_for_100_cells_acts_at_400(task):
    small = make_registered(size_id(task, 100))
    big = gym.make(size_id(task, 400), horizon=3)
    assert big.observation_space == small.observation_space and big.action_space == small.action_space
    agent = reference_policy(size_id(task, 400), big.unwrapped.config)
    obs, _ = big.reset(seed=0)
    assert big.unwrapped.core.tissue.n >= 0.9 * 400
    while True:
        a, _ = agent.predict(obs, deterministic=True)
        obs, r, term, trunc, info = big.step(a)
        assert big.observation_space.contains(obs) and np.isfinite(r)
        if term or trunc:
            break
    assert info["reason"] in ("extinct", "fixed", "progression", "toxicity", "collapse", "horizon")


def test_a_size_id_passes_gymnasiums_checker_and_vectorises():
    from gymnasium.utils.env_checker import check_env

    sid = size_id("toxicity", 400)
    check_env(gym.make(sid, horizon=4).unwrapped)
    venv = gym.make_vec(sid, 2, horizon=2)
    obs, _ = venv.reset(seed=0)
    assert obs.shape == (2, *venv.single_observation_space.shape)
    venv.close()


def test_the_size_study_runs_resumes_and_refuses_bad_arguments(tmp_path, capsys):
    """studies.tasks.sizes on one task, two sizes and one patient: the report and its records are written;
    run again, nothing is recomputed (every run is read back); bad arguments are refused by name."""
    import json

    from studies.tasks import sizes

    argv = ["--tasks", "toxicity", "--sizes", "100,400", "--n", "1", "--out", str(tmp_path),
            "--runs", str(tmp_path / "sizes_runs")]
    rows = sizes.main(argv)
    assert [r[:2] for r in rows] == [["toxicity", 100], ["toxicity", 400]]
    saved = json.loads((tmp_path / "sizes_valid.json").read_text())
    assert set(saved["records"]) == {"toxicity-n100", "toxicity-n400"}
    files = {p.name: p.stat().st_mtime_ns for p in (tmp_path / "sizes_runs").glob("*.json")}
    assert len(files) == 2 * len(sizes.POLICIES)
    assert sizes.main(argv) == rows
    assert {p.name: p.stat().st_mtime_ns for p in (tmp_path / "sizes_runs").glob("*.json")} == files
    for bad, what in ((["--sizes", "300"], "--sizes"), (["--tasks", "easy"], "--tasks"), (["--n", "0"], "--n")):
        with pytest.raises(SystemExit):
            sizes.parse_args(bad)
        assert what in capsys.readouterr().err


def test_the_size_study_scores_trained_agents_at_every_size(tmp_path):
    """--trained: the long runs of --models (here a tiny PPO saved as one) act at 100 and 400 cells; the row
    carries their seed-mean return and its paired differences from the best constant and the reference.  A
    model retrained since its record was made is scored again (the record matches on the model's fingerprint,
    the old one set aside)."""
    import json

    import stable_baselines3 as sb3

    from studies.benchmark.leaderboard import model_sha
    from studies.tasks import sizes

    d = tmp_path / "zoo" / "toxicity" / "PPO-long_s0"
    d.mkdir(parents=True)
    env = make_registered(size_id("toxicity", 100))
    sb3.PPO("MlpPolicy", env, n_steps=16, batch_size=16, device="cpu", seed=0,
            policy_kwargs={"net_arch": [8]}).save(d / "final.zip")
    (d / "final.json").write_text(json.dumps({"algo": "PPO", "label": "PPO-long", "task": "toxicity",
                                              "env": size_id("toxicity", 100)}))
    argv = ["--tasks", "toxicity", "--sizes", "100,400", "--n", "1", "--trained", "--models",
            str(tmp_path / "zoo"), "--out", str(tmp_path / "r"), "--residual", "models/residual",
            "--runs", str(tmp_path / "r" / "sizes_runs")]
    rows = sizes.main(argv)
    n_res = len(list(Path("models/residual/toxicity").glob("*/final.zip")))
    assert n_res >= 1
    assert [len(r) for r in rows] == [15, 15] and all("(1 seeds)" in r[9] for r in rows)
    assert all(f"({n_res} seeds)" in r[12] for r in rows)   # the residual agents, the reference built per size
    saved = json.loads((tmp_path / "r" / "sizes_valid.json").read_text())
    assert len(saved["records"]["toxicity-n400"]["trained"]) == 1
    assert len(saved["records"]["toxicity-n400"]["residual"]) == n_res

    key = tmp_path / "r" / "sizes_runs" / "toxicity-n400-PPO-long_s0-valid1.json"
    sb3.PPO("MlpPolicy", env, n_steps=16, batch_size=16, device="cpu", seed=1,
            policy_kwargs={"net_arch": [8]}).save(d / "final.zip")   # retrained: another final.zip
    from tissue_env.sweep import ResultFileWarning

    with pytest.warns(ResultFileWarning, match="computed for another model_sha"):
        sizes.main(argv)
    assert key.with_name(key.name + ".bad-0").exists()              # the old record set aside, not read back
    assert json.loads(key.read_text())["config"]["model_sha"] == model_sha(d)
    assert not (tmp_path / "r" / "sizes_runs" / "toxicity-n400-reference-valid1.json.bad-0").exists()


def test_the_leaderboard_carries_the_transfer_table_once_the_test_sizes_are_run(tmp_path):
    """report_transfer reads sizes.json (the test split): one row per task and size, the trained agents' return
    the mean over their seeds patient by patient, paired with that size's best constant and reference, and the
    extinct / failed rates over every episode."""
    import json

    from studies.benchmark import leaderboard

    assert leaderboard.report_transfer(tmp_path) == []          # not measured: no section
    rec = lambda rets, oc: [{"seed": s, "return": r, "outcome": o, "steps": 10, "dose": 1.0}  # noqa: E731
                            for s, r, o in zip((7, 8, 9), rets, oc)]
    ext, fix = ["extinct"] * 3, ["fixed", "extinct", "horizon"]
    cell = {"no_therapy": rec([-90.0] * 3, ["fixed"] * 3), "best_constant": rec([-30.0, -40.0, -50.0], fix),
            "reference": rec([-10.0, -12.0, -14.0], ext),
            "trained": [rec([-20.0, -20.0, -20.0], ext), rec([-10.0, -14.0, -18.0], fix)]}
    (tmp_path / "sizes.json").write_text(json.dumps({"command": "python -m studies.tasks.sizes --split test",
                                                      "seeds": [7, 8, 9], "records": {"toxicity-n400": cell}}))
    text = "\n".join(leaderboard.report_transfer(tmp_path))
    assert "## Transfer across lesion sizes" in text and "the first 3 test patients" in text
    row = next(line for line in text.splitlines() if line.startswith("| toxicity | 400 | 3 |"))
    cols = [c.strip() for c in row.strip("|").split("|")]
    assert cols[3].startswith("-40.00 [") and cols[4].startswith("-12.00 [")
    assert cols[5].startswith("28.00 [")                        # reference - best constant, paired
    assert cols[6] == "1/3 / 1/3" and cols[7] == "3/3 / 0/3"
    assert cols[8].startswith("-17.00 [") and "(2 seeds)" in cols[8]   # mean of -15, -17, -19
    assert cols[9].startswith("23.00 [") and cols[10].startswith("-5.00 [")
    assert cols[11] == "4/6 / 1/6"
    assert cols[12:] == ["-"] * 12                               # nothing set for the size, no residual yet
    # a card on more test patients than the table's: only the table's patients are read
    card = {"tasks": {"toxicity-n400": {"test": {
        "size_constant": rec([-11.0, -13.0, -15.0], ext) + [{"seed": 10, "return": -99.0, "outcome": "fixed"}],
        "chosen": rec([-8.0, -12.0, -10.0], ["extinct", "extinct", "fixed"])}}}}
    (tmp_path / "size_reference_n400.json").write_text(json.dumps(card))
    cell["residual"] = [rec([-9.0, -11.0, -13.0], ext)]
    (tmp_path / "sizes.json").write_text(json.dumps({"command": "python -m studies.tasks.sizes --split test",
                                                      "seeds": [7, 8, 9], "records": {"toxicity-n400": cell}}))
    text = "\n".join(leaderboard.report_transfer(tmp_path))
    row = next(line for line in text.splitlines() if line.startswith("| toxicity | 400 | 3 |"))
    cols = [c.strip() for c in row.strip("|").split("|")]
    assert cols[12].startswith("-13.00 [") and cols[13].startswith("1.00 [") and cols[14].startswith("-4.00 [")
    assert cols[15].startswith("-11.00 [") and "(1 seeds)" in cols[15] and cols[16].startswith("29.00 [")
    assert cols[17].startswith("1.00 [") and cols[18] == "3/3 / 0/3"   # residual - reference; its rates
    assert cols[19].startswith("-10.00 [") and cols[20].startswith("3.00 [")   # size reference; - size constant
    assert cols[21] == "2/3 / 1/3"                                     # its rates: one patient fixed
    assert cols[22].startswith("-7.00 [") and cols[23].startswith("-1.00 [")   # trained / residual - it


def test_the_speed_at_size_study_runs(tmp_path):
    """studies.speed.size_speed on two small sizes, one level, one round: its table is written, env and bare
    simulator rates are positive (the timings themselves are the study's, not this test's)."""
    from studies.speed import size_speed

    res = size_speed.main(["--sizes", "100,400", "--fidelities", "faster", "--rounds", "1", "--steps", "2",
                           "--out", str(tmp_path)])
    assert set(res) == {(100, "faster"), (400, "faster")}
    assert all(r["env"][0] > 0 and r["bare"][0] > 0 for r in res.values())
    assert "env / bare" in (tmp_path / "size_speed.md").read_text()


def test_the_speed_at_size_study_times_the_vector_env_at_size(tmp_path):
    """--vector 2: the native vector env of the size id, beside one env at the same size, in a second table."""
    from studies.speed import size_speed

    res = size_speed.main(["--sizes", "400", "--fidelities", "faster", "--rounds", "1", "--steps", "4",
                           "--vector", "2", "--out", str(tmp_path)])
    rec = res["vector"][(400, "faster")]
    assert rec["single"][0] > 0 and rec["vector"][0] > 0 and rec["ratio"][0] == rec["vector"][0] / rec["single"][0]
    assert "vector env (2 envs): env steps/s" in (tmp_path / "size_speed.md").read_text()


def test_the_fidelity_study_runs_at_a_lesion_size(tmp_path, capsys):
    """--n0 400: the fidelity levels compared on the size id (its reference-fidelity episodes are the size
    id's own), written beside the 100-cell report, not over it; a size without an id is refused by name."""
    import json

    from agents import reference_policy
    from studies.tasks import fidelity
    from tissue_env.evaluation import VALID_SEEDS, evaluate

    fidelity.main(["--tasks", "collateral", "--n", "2", "--n0", "400", "--out", str(tmp_path)])
    got = json.loads((tmp_path / "fidelity_n400.json").read_text())
    assert got["n0"] == 400 and not (tmp_path / "fidelity.json").exists()
    sid = size_id("collateral", 400)
    direct = evaluate(lambda cfg: reference_policy(sid, cfg), sid, list(VALID_SEEDS[:2]))
    assert [r["return"] for r in got["records"]["collateral/reference"]["reference"]] == \
        [r["return"] for r in direct]
    assert set(got["records"]["collateral/reference"]) == {"reference", "fast", "faster"}
    with pytest.raises(SystemExit):
        fidelity.parse_args(["--n0", "300"])
    assert "--n0 = 300 is invalid" in capsys.readouterr().err
