"""studies.benchmark.ceiling: one run per (task, policy or budget, seed), resumable; settings checked first."""
import json

import pytest

from studies.benchmark import ceiling


def test_runs_name_every_setting_and_pair_the_patients(tmp_path):
    args = ceiling.parse_args(["--tasks", "toxicity,hidden", "--n", "3", "--scales", "1,2", "--out", str(tmp_path),
                               "--runs", str(tmp_path / "ceiling_runs")])
    rs = ceiling.runs(args, [50_000, 50_001, 50_002])
    keys = [r.key for r in rs]
    assert len(set(keys)) == len(keys) == 2 * 4 * 3   # reference, constant, two budgets; three patients each
    for task in ("toxicity", "hidden"):
        for agent in ("reference", "best_constant", "planner"):
            assert sorted(r.seed for r in rs if r.config["task"] == task and r.config["agent"] == agent
                          and r.config.get("scale", 1) == 1) == [50_000, 50_001, 50_002]
    plan = [r for r in rs if r.config["agent"] == "planner"]
    assert {r.config["planner"]["candidates"] for r in plan} == {8, 16}   # doubling
    other = ceiling.runs(ceiling.parse_args(["--tasks", "toxicity", "--n", "3", "--hold", "4",
                                             "--out", str(tmp_path)]), [50_000])
    assert not ({r.key for r in other if r.config["agent"] == "planner"} & set(keys))   # a new setting, new runs


@pytest.mark.parametrize("argv,what", [(["--tasks", "easy"], "--tasks"), (["--scales", "2,1"], "--scales"),
                                       (["--scales", "a"], "--scales"), (["--n", "0"], "--n"),
                                       (["--split", "test", "--n", "201"], "--n"), (["--hold", "0"], "hold"),
                                       (["--candidates", "1"], "candidates"), (["--workers", "0"], "--workers"),
                                       (["--tasks", "toxicity", "--particles", "8"], "--particles"),
                                       (["--tasks", "hidden", "--particles", "1"], "particles"),
                                       (["--tag", "../x"], "--tag")])
def test_bad_arguments_are_refused(argv, what, capsys):
    with pytest.raises(SystemExit):
        ceiling.parse_args(argv)
    assert what in capsys.readouterr().err


def test_a_tiny_study_runs_and_resumes(tmp_path):
    """One patient, a one-decision planner (hold = the whole horizon): the report and its records are written;
    run again, nothing is recomputed."""
    argv = ["--tasks", "toxicity", "--n", "1", "--scales", "1", "--horizon", "1", "--hold", "150",
            "--candidates", "2", "--futures", "1", "--out", str(tmp_path), "--runs", str(tmp_path / "ceiling_runs")]
    ceiling.main(argv)
    md = (tmp_path / "ceiling_valid.md").read_text()
    assert "| toxicity | planner h1x150-c2-f1-i1-cem-fast-p0 | 2 | 1 |" in md
    data = json.loads((tmp_path / "ceiling_valid.json").read_text())
    recs = data["tasks"]["toxicity"]
    assert data["seeds"] == [50_000]
    assert [r["seed"] for r in recs["reference"]] == [50_000] == [r["seed"] for r in recs["best_constant"]]
    (plan,) = recs["planner"].values()
    assert plan["budget"] == 2 and plan["records"][0]["seconds"] > 0
    files = sorted((tmp_path / "ceiling_runs").glob("*.json"))
    assert len(files) == 3
    stamp = {f.name: f.stat().st_mtime_ns for f in files}
    ceiling.main(argv)
    assert {f.name: f.stat().st_mtime_ns for f in sorted((tmp_path / "ceiling_runs").glob("*.json"))} == stamp


def test_a_tail_names_its_runs_and_plays_the_reference(tmp_path):
    """--tail T --tail-policy reference: new run keys (the runs without a tail keep theirs), and a run's planner
    doses its rollouts' tails with the task's reference policy."""
    base = ["--tasks", "toxicity", "--n", "1", "--scales", "1", "--horizon", "1", "--hold", "150",
            "--candidates", "2", "--futures", "1", "--out", str(tmp_path), "--runs", str(tmp_path / "ceiling_runs")]
    plain = {r.key for r in ceiling.runs(ceiling.parse_args(base), [50_000])}
    tailed = ceiling.runs(ceiling.parse_args(base + ["--tail", "2", "--tail-policy", "reference"]), [50_000])
    planner = [r for r in tailed if r.config["agent"] == "planner"]
    assert [r.key.endswith("-t2reference+base-s50000") for r in planner] == [True]
    assert {r.key for r in tailed if r.config["agent"] != "planner"} <= plain and planner[0].key not in plain
    rec = ceiling.episode(planner[0].config, 50_000)
    assert rec["seconds"] > 0 and rec["outcome"] in ("extinct", "fixed", "progression", "toxicity", "horizon")


def test_particles_run_the_observation_only_planner(tmp_path):
    """--particles K: new run keys ending in -obs<K> (the full-information runs keep theirs), a report named
    ..._obs<K> (then _<tag>), and each run's planner is agents.BeliefPlanner with K training patients."""
    base = ["--tasks", "hidden", "--n", "1", "--scales", "1", "--horizon", "1", "--hold", "150",
            "--candidates", "2", "--futures", "1", "--out", str(tmp_path), "--runs", str(tmp_path / "ceiling_runs")]
    full = {r.key for r in ceiling.runs(ceiling.parse_args(base), [50_000])}
    seen = ceiling.runs(ceiling.parse_args(base + ["--particles", "4"]), [50_000])
    planner = [r for r in seen if r.config["agent"] == "planner"]
    assert [r.key.endswith("-obs4-s50000") for r in planner] == [True] and planner[0].key not in full
    assert planner[0].config["planner"]["particles"] == 4
    ceiling.main(base + ["--particles", "4", "--tag", "t1"])   # --tag: the report's name, not the runs'
    data = json.loads((tmp_path / "ceiling_valid_obs4_t1.json").read_text())
    (plan,) = data["tasks"]["hidden"]["planner"].values()
    assert plan["settings"]["particles"] == 4 and plan["records"][0]["seed"] == 50_000
