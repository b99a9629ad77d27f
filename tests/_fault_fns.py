"""Study functions for tests/test_process_faults.py (importable by spawned pool workers)."""
import os
import time


def sleepy(cfg, seed):
    """Mark this worker's pid, sleep cfg['t'] seconds, return."""
    if cfg.get("mark"):
        open(f"{cfg['mark']}.{os.getpid()}", "w").close()
    time.sleep(cfg["t"])
    return {"pid": os.getpid(), "seed": seed}
