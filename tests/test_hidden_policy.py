"""The biopsy task's per-phenotype diagnostic (studies.tasks.hidden_policy)."""
from __future__ import annotations

import json

import numpy as np


def test_the_diagnostic_logs_every_dose_of_every_episode_and_splits_by_phenotype(tmp_path):
    from studies.tasks import hidden_policy
    from tissue_env.evaluation import VALID_SEEDS

    rows = hidden_policy.main(["--valid", "3", "--models", str(tmp_path / "none"), "--out", str(tmp_path)])
    got = json.loads((tmp_path / "hidden_policy.json").read_text())
    assert got["seeds"] == [int(s) for s in VALID_SEEDS[:3]]
    for name in ("reference", "oracle"):
        eps = got["episodes"][name]
        assert len(eps) == 3
        for e in eps:
            doses = np.array(e["doses"])
            assert doses.shape == (e["steps"], 2) and ((doses >= 0) & (doses <= 1)).all()
        # the oracle knows the phenotype: it gives only the matching therapy
        if name == "oracle":
            for e in eps:
                k = {"a0": 0, "p0": 1}[e["variant"]]   # raise_a0 acts on a0 mutants, lower_p0 on p0 ones
                assert np.array(e["doses"])[:, 1 - k].max() == 0.0 < np.array(e["doses"])[:, k].mean()
    cured = {(r[0], r[1]): r[2] for r in rows}
    assert sum(int(c.split("/")[1]) for (a, _), c in cured.items() if a == "reference") == 3
