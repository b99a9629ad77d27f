"""Agents trained at a lesion size: the zoo's run on the size's id (training patients, checkpoint chosen on
validation patients at the size), scored on test patients at the size beside the 100-cell agents moved there."""
from __future__ import annotations

import json
import shutil

import pytest

from studies.tasks import size_training as st
from tissue_env.envs import size_id
from tissue_env.evaluation import SPLITS


def test_a_size_trained_agent_trains_at_the_size_and_is_paired_with_the_transferred_one(tmp_path, monkeypatch):
    from tissue_env.training import zoo

    monkeypatch.setattr(zoo, "CURVE_SEEDS", 2)
    monkeypatch.setattr(zoo, "BUDGET", {**zoo.BUDGET, "PPO-norm": 128})
    monkeypatch.setattr(zoo, "HYPER", {**zoo.HYPER, "PPO": dict(zoo.HYPER["PPO"], n_steps=32, batch_size=64,
                                                                    n_epochs=1)})
    moved = tmp_path / "zoo" / "toxicity" / "PPO-norm_s0"
    shutil.copytree(st.Path("models/zoo/toxicity/PPO-norm_s0"), moved)
    argv = ["--tasks", "toxicity", "--n0", "400", "--seeds", "0", "--test", "2", "--workers", "1",
            "--models", str(tmp_path / "m"), "--state", str(tmp_path / "s"), "--zoo", str(tmp_path / "zoo"),
            "--out", str(tmp_path)]
    dump = st.main(argv)["toxicity"]
    meta = json.loads((tmp_path / "m" / "toxicity" / "PPO-norm-n400_s0" / "final.json").read_text())
    assert meta["env"] == size_id("toxicity", 400) and meta["patients"] == "train"
    assert meta["curve_seeds"] == [SPLITS["valid"][0], SPLITS["valid"][1]]
    recs = dump["records"]
    assert [r["seed"] for r in recs["size-trained"][0]] == list(SPLITS["test"][:2])
    assert [r["seed"] for r in recs["transferred"][0]] == list(SPLITS["test"][:2])
    md = (tmp_path / "size_training_n400.md").read_text()
    row = next(line for line in md.splitlines() if line.startswith("| toxicity | 400 | 2 |"))
    assert row.count(" - |") >= 4          # no size card on these 2 patients: said, not paired with others


@pytest.mark.parametrize("argv,what", [(["--n0", "100"], "--n0"), (["--tasks", "easy"], "--tasks"),
                                       (["--algo", "SelfPlayPPO"], "--algo"), (["--test", "0"], "--test"),
                                       (["--seeds", "x"], "--seeds"), (["--seeds", "-1"], "--seeds")])
def test_bad_arguments_are_refused(argv, what, capsys):
    with pytest.raises(SystemExit):
        st.parse_args(argv)
    assert what in capsys.readouterr().err
