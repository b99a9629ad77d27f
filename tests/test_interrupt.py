"""Ctrl-C inside TherapyEnv.step (issue 24, point 4): a KeyboardInterrupt injected while the tissue is being
stepped (between two compiled chunks, where a real SIGINT surfaces: tests/test_bounded.py) leaves the env exactly
as before the step, so its next steps are an uninterrupted twin's bit for bit; one that arrives after the tissue
has advanced leaves the env unusable until reset(), and says so."""
import numpy as np
import pytest

from tissue_env.envs import preset
from tissue_env.envs.core import TherapyCore
from tissue_env.envs.therapy_env import TherapyEnv
from tissue_env.sim import driver


def _pair(task, **kw):
    cfg = preset(task, **kw)
    a, b = TherapyEnv(cfg), TherapyEnv(cfg)
    assert np.array_equal(a.reset(seed=5)[0], b.reset(seed=5)[0])
    return a, b


def _same(ra, rb):
    (oa, ra_, ta, ua, ia), (ob, rb_, tb, ub, ib) = ra, rb
    assert np.array_equal(oa, ob) and ra_ == rb_ and (ta, ua) == (tb, ub)
    assert ia.keys() == ib.keys()
    for k in ia:
        assert np.array_equal(ia[k], ib[k]), k


@pytest.mark.parametrize("task, kw", [("toxicity", {}), ("hidden", dict(fidelity="fast")),
                                      ("resistance", dict(fidelity="fast"))])
def test_ctrl_c_within_the_tissue_step_leaves_the_env_as_before(monkeypatch, task, kw):
    a, b = _pair(task, **kw)
    dose = np.full(a.action_space.shape, 0.3, np.float32)
    for _ in range(3):
        _same(a.step(dose), b.step(dose))
    real = driver.run_steps
    calls = []

    def interrupted(*args):
        calls.append(1)
        if len(calls) == 3:
            raise KeyboardInterrupt   # between two chunks of the step's compiled loop
        return real(*args)

    monkeypatch.setattr(driver, "CHUNK_CELL_STEPS", 7 * a.core.tissue.n)   # several chunks per control step
    monkeypatch.setattr(driver, "run_steps", interrupted)
    before = (a.core.conc.copy(), a.core.effects.copy(), a.core.doses.copy(), a.core.tox, a.core.t,
              a.core.tissue.time_steps, a.core.tissue.types)
    with pytest.raises(KeyboardInterrupt):
        a.step(2 * dose)   # another dose: the concentration and the cell types had moved
    assert len(calls) == 3
    monkeypatch.undo()
    after = (a.core.conc, a.core.effects, a.core.doses, a.core.tox, a.core.t, a.core.tissue.time_steps,
             a.core.tissue.types)
    for x, y in zip(before, after):
        assert np.array_equal(x, y) if isinstance(x, np.ndarray) else x == y
    assert a.core.unusable is None
    for d in (2 * dose, np.zeros_like(dose), dose, dose):   # the uninterrupted twin's steps, bit for bit
        ra = a.step(d)
        _same(ra, b.step(d))
        if ra[2] or ra[3]:
            break


def test_ctrl_c_after_the_tissue_advanced_leaves_the_env_unusable_until_reset(monkeypatch):
    a, b = _pair("toxicity")
    dose = np.full(a.action_space.shape, 0.5, np.float32)
    a.step(dose)
    real = TherapyCore.summary

    def interrupted(self):
        raise KeyboardInterrupt

    monkeypatch.setattr(TherapyCore, "summary", interrupted)   # the first thing a step reads after the tissue
    with pytest.raises(KeyboardInterrupt):
        a.step(dose)
    monkeypatch.setattr(TherapyCore, "summary", real)
    with pytest.raises(RuntimeError, match=r"step\(\) after the step from control step 1 interrupted by "
                                           r"KeyboardInterrupt after the tissue had advanced: the env is "
                                           r"unusable until reset\(\)"):
        a.step(dose)
    with pytest.raises(RuntimeError, match="unusable until reset"):
        a.step_doses(np.full(1, 0.5))   # the vector env's lanes' entry too
    # reset makes it whole again: the same episode as a fresh env's
    oa, _ = a.reset(seed=9)
    ob, _ = b.reset(seed=9)
    assert np.array_equal(oa, ob) and a.core.unusable is None
    _same(a.step(dose), b.step(dose))


def test_an_interrupt_after_the_core_step_but_before_step_returns_also_marks_it(monkeypatch):
    a, _ = _pair("toxicity")
    dose = np.full(a.action_space.shape, 0.5, np.float32)

    def interrupted(*args, **kw):
        raise KeyboardInterrupt

    monkeypatch.setattr(a.core, "info", interrupted)   # after the core stepped: the caller never saw the step
    with pytest.raises(KeyboardInterrupt):
        a.step(dose)
    monkeypatch.undo()
    with pytest.raises(RuntimeError, match="the step from control step 0 interrupted by KeyboardInterrupt"):
        a.step(dose)
