"""How a lane's step results cross the channel: arrays as raw bytes (pickling a
small ndarray costs ~5 us each way and the reply is on the vector step's
critical path, results/bench_env.md); other replies pickle as they are."""
from __future__ import annotations

import numpy as np

# Step results cross the channel with their arrays as raw bytes: pickling a small ndarray costs ~5 us each way
# and the reply is on the vector step's critical path (results/bench_env.md).  Other replies pickle as is.
_ND = "\x00nd"


def _enc_array(a):
    return (_ND, a.dtype.str, a.shape, a.tobytes())


def _dec_array(t):
    return np.frombuffer(t[3], dtype=t[1]).reshape(t[2]).copy()


def _enc_obs(obs):
    if type(obs) is dict:
        return {k: _enc_array(v) for k, v in obs.items()}
    return _enc_array(obs)


def _dec_obs(obs):
    if type(obs) is dict:
        return {k: _dec_array(v) for k, v in obs.items()}
    return _dec_array(obs)


def _enc_info(info):
    return {k: _enc_array(v) if type(v) is np.ndarray else v for k, v in info.items()}


def _dec_info(info):
    for k, v in info.items():
        if type(v) is tuple and len(v) == 4 and v[0] == _ND:
            info[k] = _dec_array(v)
    return info


def encode_step(r):
    """(obs, reward, terminated, truncated, info[, (obs, info) after a same-step reset or None])"""
    out = (_enc_obs(r[0]), r[1], r[2], r[3], _enc_info(r[4]))
    if len(r) == 6:
        out += (None if r[5] is None else (_enc_obs(r[5][0]), _enc_info(r[5][1])),)
    return out


def decode_step(r):
    out = (_dec_obs(r[0]), r[1], r[2], r[3], _dec_info(r[4]))
    if len(r) == 6:
        out += (None if r[5] is None else (_dec_obs(r[5][0]), _dec_info(r[5][1])),)
    return out


ENCODED = ("step", "step_reset")  # the commands whose replies go through encode_step / decode_step
