"""The collateral task: its reference policy reads each patient's resident a0
from the tissue's mechanics and doses the poorly selective therapy as hard as
that patient's tissue can take; a constant dose cannot (python -m studies.tasks.discrimination
measures it on 100 test seeds: results/discrimination.md)."""
import numpy as np
import pytest

from agents import ConstantDose, ResidentLossFeedback, reference_policy
from tissue_env.envs.therapy_env import make_registered
from tissue_env.evaluation import TRAIN_SEEDS, evaluate, paired

TASK = "tissue_env/TherapyCollateral-v0"


def test_reference_policy_is_the_resident_loss_feedback():
    env = make_registered(TASK)
    assert isinstance(reference_policy(TASK, env.config), ResidentLossFeedback)


def test_resident_a0_is_read_from_the_mechanics():
    env = make_registered(TASK)
    core = env.unwrapped.core
    ag = ResidentLossFeedback(env.config)
    for seed in TRAIN_SEEDS[:6]:
        obs, _ = env.reset(seed=seed)
        est = ag._resident_a0(np.asarray(obs, np.float64), np.zeros(ag.k))
        true = env.config.resident.a0 * core.patient.factors["a0"]
        assert abs(est - true) < 0.02, (seed, est, true)


def test_dose_is_larger_where_the_tissue_has_more_room():
    env = make_registered(TASK)
    core = env.unwrapped.core
    ag = ResidentLossFeedback(env.config)
    j = [t.name for t in env.config.therapies].index("raise_a0")
    pairs = []
    for seed in TRAIN_SEEDS[:10]:
        obs, _ = env.reset(seed=seed)
        d, _ = ag.predict(obs, None, np.array([True]))
        pairs.append((core.patient.factors["a0"], float(d[j])))
    phi, dose = np.array(pairs).T
    assert np.corrcoef(phi, dose)[0, 1] < -0.9
    assert dose.max() - dose.min() > 0.3


def test_oracle_needs_the_privileged_factor():
    env = make_registered(TASK)
    with pytest.raises(ValueError, match="factor_a0"):
        ResidentLossFeedback(env.config, known_a0=True)


@pytest.mark.slow
@pytest.mark.parametrize("constant", ["chosen", (0.4, 1.0, 0.8)])
def test_reference_beats_the_best_constant_on_a_hundred_training_seeds(constant):
    """Beats as the benchmark says it: the paired 95 % interval (reference - constant, seed by seed) lies above
    0.  The constants: the discrimination study's choice (catalog.best_constant: the grid on training
    seeds, its top 5 on validation seeds) and (0.4, 1.0, 0.8), the choice the same study made among the top 5 on
    the test seeds before the validation split (it scores better than the validation choice there)."""
    from tissue_env.envs.catalog import best_constant

    if constant == "chosen":
        constant = tuple(best_constant(TASK))
    # 100 patients: collateral's returns are heavy-tailed (a collapse costs ~-150), and on 32 the chosen constant
    # was not told apart (+23.1 [-19.1, 65.2]); the benchmark's claim is on 100 patients too
    seeds = TRAIN_SEEDS[100:200]
    ref = evaluate(lambda cfg: reference_policy(TASK, cfg), TASK, seeds, workers=2)
    best = evaluate(lambda cfg: ConstantDose(cfg, list(constant)), TASK, seeds, workers=2)
    d = paired(ref, best)
    assert d.lo > 0, (constant, str(d))
