"""Study functions for tests/test_process_faults.py (importable by spawned pool workers)."""
import os
import time


def sleepy(cfg, seed):
    """Mark this worker's pid, sleep cfg['t'] seconds, return."""
    if cfg.get("mark"):
        open(f"{cfg['mark']}.{os.getpid()}", "w").close()
    time.sleep(cfg["t"])
    return {"pid": os.getpid(), "seed": seed}


class Faulty:
    """An agent that fails on its first predict, as ``how`` says: "sigkill" (what the OOM killer does), "exit"
    (sys.exit(3)), "os_exit" (os._exit(7)), "keyboard" (KeyboardInterrupt), "error" (ValueError)."""

    def __init__(self, agent, how):
        self.agent, self.how = agent, how

    def predict(self, obs, state=None, episode_start=None, deterministic=True):
        import signal
        import sys

        if self.how == "sigkill":
            os.kill(os.getpid(), signal.SIGKILL)
            time.sleep(60)
        if self.how == "exit":
            sys.exit(3)
        if self.how == "os_exit":
            os._exit(7)
        if self.how == "keyboard":
            raise KeyboardInterrupt
        if self.how == "slow":   # a long episode: marks this worker's pid, then sleeps
            open(f"{os.environ['TISSUE_MARK']}.{os.getpid()}", "w").close()
            time.sleep(120)
        raise ValueError("the agent failed")


class FailsOnCall:
    """No therapy for a batch, failing (ValueError) on predict call ``n``."""

    def __init__(self, n, k=2):
        self.n, self.k, self.calls = n, k, 0

    def predict(self, obs, state=None, episode_start=None, deterministic=True):
        import numpy as np

        self.calls += 1
        if self.calls == self.n:
            raise ValueError(f"the agent failed on call {self.n}")
        return np.zeros((len(obs), self.k), np.float32), state
