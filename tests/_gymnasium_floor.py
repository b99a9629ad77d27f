"""Run by tests/test_clients.py::test_the_vector_envs_work_on_the_gymnasium_floor in a subprocess whose path
puts the floor version of Gymnasium (pyproject's ``gymnasium>=X``) first: what needs ``AutoresetMode``
(gymnasium.make_vec on the native env in each autoreset mode, against Gymnasium's SyncVectorEnv;
make_sb3_vec_env; bench.evaluate(n_envs=)) and the env checker."""
import sys

import gymnasium as gym
import numpy as np
from gymnasium.utils.env_checker import check_env
from gymnasium.vector import AutoresetMode

import tissue_env  # noqa: F401
from agents import ConstantDose
from tissue_env.evaluation import evaluate

assert gym.__version__ == sys.argv[1], (gym.__version__, sys.argv[1])

KW = dict(n0=40, horizon=3, control_interval=0.5, warmup=0.5)
ID = "tissue_env/Therapy-v0"
for mode in AutoresetMode:
    native = gym.make_vec(ID, num_envs=2, autoreset_mode=mode, workers=2, **KW)
    sync = gym.make_vec(ID, num_envs=2, vectorization_mode="sync", vector_kwargs={"autoreset_mode": mode}, **KW)
    out = [v.reset(seed=0)[0] for v in (native, sync)]
    assert np.array_equal(*out), mode
    for t in range(3 if mode is AutoresetMode.DISABLED else 5):
        a = np.full((2, 2), 0.5, np.float32)
        r = [v.step(a) for v in (native, sync)]
        assert all(np.array_equal(x, y) for x, y in zip(r[0][:4], r[1][:4])), (mode, t)
    native.close()
    sync.close()
check_env(gym.make(ID, **KW).unwrapped)
rec = evaluate(lambda cfg: ConstantDose(cfg, [0.5, 0.5]), ID, seeds=[0, 1, 2], overrides=KW, n_envs=2)
assert [r["return"] for r in rec] == [r["return"] for r in evaluate(
    lambda cfg: ConstantDose(cfg, [0.5, 0.5]), ID, seeds=[0, 1, 2], overrides=KW)]
try:
    import stable_baselines3  # noqa: F401
except ImportError:
    pass
else:
    from tissue_env.envs.sb3 import make_sb3_vec_env

    venv = make_sb3_vec_env(ID, n_envs=2, seed=0, workers=1, **KW)
    venv.reset()
    for _ in range(4):
        venv.step(np.full((2, 2), 0.5, np.float32))
    venv.close()
print("floor ok", gym.__version__)
