"""Off-policy evaluation from logged episodes: fitted Q evaluation (FQE),
per-decision importance sampling (PDIS), weighted importance sampling (WIS,
trajectory-wise self-normalised) and the per-decision doubly robust
estimator (DR, Jiang & Li 2016, with FQE's Q), of the undiscounted return
(gamma = 1: the tasks' return), for several candidate policies at once.

A candidate is anything with ``predict``; its probability of each logged
action comes from replaying it along the logged observations
(:func:`replay_probs`: its own memory built from what it would have seen),
as a distribution over the dose grid: the one-hot of its rounded dose for a
deterministic policy, ``last_p`` for a stochastic one
(:class:`agents.behaviour.Behaviour`).  The behaviour's probability is the
one logged (``behaviour_prob``).
"""
from __future__ import annotations

import math
import time

import numpy as np
import torch
from torch.nn import functional as F

from tissue_env._checks import invalid

from .learners import obs_stats, reward_scale


def episodes(dataset):
    """Logged episodes as dicts: obs (T + 1, d), action (T,) grid indices, reward (T,), prob (T,).

    :param dataset: a Minari dataset of this package.
    :returns: the list of episode dicts.
    """
    out = []
    for e in dataset.iterate_episodes():
        out.append({"obs": np.asarray(e.observations, np.float64),
                    "action": np.asarray(e.infos["action_index"], np.int64)[1:],
                    "reward": np.asarray(e.rewards, np.float64),
                    "prob": np.asarray(e.infos["behaviour_prob"], np.float64)[1:]})
    return out


def check_episodes(eps, where, prob=True):
    """Refuse logged episodes an estimator cannot use, before any work (empty data failed with "max() arg is
    an empty sequence", a zero-length episode with "negative dimensions", and a NaN reward or a behaviour
    probability of 0 gave NaN estimates without a word): ``ValueError`` naming the caller, the episode, the
    step, the value and what is allowed.

    :param eps: episodes as :func:`episodes` returns them (dicts with obs (T + 1, d), action (T,), reward (T,),
        prob (T,))
    :param where: the caller's name, for the message
    :param prob: whether the behaviour probabilities are checked (the estimators that weight by them)
    :returns: None
    :raises ValueError: no episodes, an episode without a field or of zero length, fields whose lengths do not
        match, a non-finite observation or reward, an action index < 0, or (with ``prob``) a behaviour
        probability outside (0, 1]
    """
    try:
        n = len(eps)
    except TypeError:
        raise invalid(f"{where}: eps", eps, "a list of logged episodes (tissue_env.offline.ope.episodes)",
                      width=60, why=f"a {type(eps).__name__}") from None
    if n == 0:
        raise ValueError(f"{where}: no episodes (empty data); allowed: at least one logged episode")
    need = ("obs", "action", "reward") + (("prob",) if prob else ())
    for i, e in enumerate(eps):
        miss = [f for f in need if not hasattr(e, "keys") or f not in e]
        if miss:
            raise ValueError(f"{where}: episode {i} has no field(s) {miss}; allowed: dicts with {list(need)}")
        T = len(e["action"])
        if T == 0:
            raise ValueError(f"{where}: episode {i} has zero length (no decision); allowed: episodes of at least "
                             f"one step")
        obs = np.asarray(e["obs"])
        if obs.ndim != 2 or len(obs) != T + 1:
            raise ValueError(f"{where}: episode {i} has observations of shape {obs.shape} for {T} step(s); "
                             f"allowed: (T + 1, d) = ({T + 1}, d)")
        for f in ("reward",) + (("prob",) if prob else ()):
            if len(e[f]) != T:
                raise ValueError(f"{where}: episode {i} has {len(e[f])} {f} entries for {T} action(s); allowed: "
                                 f"one per step")
        r = np.asarray(e["reward"], np.float64)
        bad = np.flatnonzero(~np.isfinite(r))
        if len(bad):
            raise ValueError(f"{where}: episode {i} has reward {float(r[bad[0]])!r} at step {int(bad[0])}; allowed: "
                             f"finite rewards")
        bad = np.flatnonzero(~np.isfinite(obs).all(1))
        if len(bad):
            raise ValueError(f"{where}: episode {i} has a non-finite observation at step {int(bad[0])}: "
                             f"{obs[bad[0]].tolist()}; allowed: finite numbers")
        a = np.asarray(e["action"])
        if a.dtype.kind not in "iu" or (a < 0).any():
            raise ValueError(f"{where}: episode {i} has action indices {a.tolist()[:8]} (dtype {a.dtype}); "
                             f"allowed: grid indices, integers >= 0")
        if prob:
            p = np.asarray(e["prob"], np.float64)
            bad = np.flatnonzero(~((p > 0) & (p <= 1)))
            if len(bad):
                raise ValueError(f"{where}: episode {i} has behaviour probability {float(p[bad[0]])!r} at step "
                                 f"{int(bad[0])}; allowed: (0, 1] (the logged action's probability under the "
                                 f"behaviour: 0 would make the importance weight infinite)")


def _check_probs(eps, probs, where, n_actions=None):
    """The candidate's distributions (one (T, A) array per episode) against the episodes."""
    if len(probs) != len(eps):
        raise ValueError(f"{where}: {len(probs)} candidate distribution(s) for {len(eps)} episodes; allowed: one "
                         f"per episode")
    for i, (e, p) in enumerate(zip(eps, probs)):
        p = np.asarray(p)
        T = len(e["action"])
        if p.ndim != 2 or len(p) != T or (n_actions is not None and p.shape[1] != n_actions):
            raise ValueError(f"{where}: episode {i}: the candidate's distribution has shape {p.shape}; allowed: "
                             f"({T}, {n_actions if n_actions is not None else 'grid size'})")
        if int(np.max(e["action"])) >= p.shape[1]:
            raise ValueError(f"{where}: episode {i} has action index {int(np.max(e['action']))}; allowed: grid "
                             f"indices in [0, {p.shape[1] - 1}]")
        bad = np.flatnonzero(~(np.isfinite(p) & (p >= 0) & (p <= 1)).all(1))
        if len(bad):
            raise ValueError(f"{where}: episode {i}: the candidate's probabilities at step {int(bad[0])} are "
                             f"{p[bad[0]].tolist()}; allowed: numbers in [0, 1]")


def replay_probs(policy, eps, grid):
    """Per episode, the candidate's distribution over the grid at each of its T decisions (T, A); all
    episodes advance together, one batched ``predict`` per time step (the memory of each passed back).

    :param policy: anything with ``predict`` (the Stable-Baselines3 signature)
    :param eps: logged episodes (:func:`episodes`), checked by :func:`check_episodes`
    :param grid: the dose grid
    :returns: one (T, A) array per episode
    :raises ValueError: episodes :func:`check_episodes` refuses
    """
    check_episodes(eps, "replay_probs", prob=False)
    if hasattr(policy, "reset"):
        policy.reset()
    T = max(len(e["action"]) for e in eps)
    out = [np.zeros((len(e["action"]), grid.n)) for e in eps]
    states = [None] * len(eps)
    for t in range(T):
        live = [i for i, e in enumerate(eps) if len(e["action"]) > t]
        obs = np.stack([eps[i]["obs"][t] for i in live])
        st = [states[i] for i in live]
        a, new = policy.predict(obs, None if all(s is None for s in st) else st,
                                np.full(len(live), t == 0), deterministic=True)
        p = getattr(policy, "last_p", None)
        if p is None or len(p) != len(live):
            p = np.eye(grid.n)[grid.indices(grid.codec.doses_batch(np.asarray(a).reshape(len(live), -1)))]
        for j, i in enumerate(live):
            out[i][t] = p[j]
            states[i] = None if new is None else new[j]
    return out


def importance(eps, probs):
    """PDIS and WIS estimates (and the effective sample size of the trajectory weights).

    :param eps: logged episodes (:func:`episodes`)
    :param probs: the candidate's distribution over the grid, one (T, A) array per episode
    :returns: {pdis, wis, ess, matched}
    :raises ValueError: episodes :func:`check_episodes` refuses (empty, zero-length, a non-finite reward, a
        behaviour probability outside (0, 1]), or distributions that do not match them
    """
    check_episodes(eps, "importance")
    _check_probs(eps, probs, "importance")
    pdis, G, W = [], [], []
    for e, p in zip(eps, probs):
        rho = p[np.arange(len(e["action"])), e["action"]] / e["prob"]
        w = np.cumprod(rho)
        pdis.append(float(np.sum(w * e["reward"])))
        G.append(float(e["reward"].sum()))
        W.append(float(w[-1]))
    G, W = np.array(G), np.array(W)
    wis = float(np.sum(W * G) / W.sum()) if W.sum() > 0 else math.nan
    ess = float(W.sum() ** 2 / np.sum(W ** 2)) if W.sum() > 0 else 0.0
    return {"pdis": float(np.mean(pdis)), "wis": wis, "ess": ess, "matched": int(np.sum(W > 0))}


class _Ensemble(torch.nn.Module):
    """C independent MLPs (two hidden layers) evaluated in one batched call."""

    def __init__(self, C, d, A, H):
        super().__init__()
        def lin(i, o):
            b = 1 / math.sqrt(i)
            return (torch.nn.Parameter(torch.empty(C, i, o).uniform_(-b, b)),
                    torch.nn.Parameter(torch.empty(C, 1, o).uniform_(-b, b)))
        self.w1, self.b1 = lin(d, H)
        self.w2, self.b2 = lin(H, H)
        self.w3, self.b3 = lin(H, A)

    def forward(self, x):   # x (B, d) shared, or (C, B, d)
        if x.dim() == 2:
            x = x.expand(self.w1.shape[0], *x.shape)
        x = F.relu(torch.baddbmm(self.b1, x, self.w1))
        x = F.relu(torch.baddbmm(self.b2, x, self.w2))
        return torch.baddbmm(self.b3, x, self.w3)


def _fqe_arrays(eps, probs_list, n_actions):
    """FQE's flat arrays: observations, next observations, actions, rewards, done flags, each episode's first
    index, the reward scale, every candidate's distribution at the next observation (``P``, zero after the last
    step) and at each episode's start (``P0``), and the targets' clip range ``(lo, hi)``.

    :param eps: the logged episodes.
    :param probs_list: per candidate, its (T, A) distributions per episode.
    :param n_actions: the size of the grid.
    :returns: ``(obs, nobs, act, rew, done, first, scale, P, P0, lo, hi)``.
    """
    C = len(probs_list)
    obs = np.concatenate([e["obs"][:-1] for e in eps])
    nobs = np.concatenate([e["obs"][1:] for e in eps])
    act = np.concatenate([e["action"] for e in eps])
    rew = np.concatenate([e["reward"] for e in eps])
    done = np.concatenate([np.r_[np.zeros(len(e["action"]) - 1), 1.0] for e in eps])
    first = np.cumsum([0] + [len(e["action"]) for e in eps])[:-1]
    scale = reward_scale({"episode": np.concatenate([np.full(len(e["action"]), i) for i, e in enumerate(eps)]),
                          "reward": rew})
    # pi_c at the next observation (zero after the last step: done)
    P = np.zeros((C, len(obs), n_actions), np.float32)
    for c, probs in enumerate(probs_list):
        cat = np.concatenate(probs)
        P[c, :-1] = cat[1:]
    P[:, done.astype(bool)] = 0.0
    P0 = np.stack([np.concatenate(probs)[first] for probs in probs_list]).astype(np.float32)
    # the targets are clipped to the span of the logged returns (10 % beyond either end; at most 0 when no
    # reward is positive, as in every task): with gamma = 1 the extrapolated Q of actions the data never took
    # otherwise feeds on itself and diverges (the deadly triad); no policy's remaining return leaves that span
    # far, since the data include failures charged to the horizon
    rets = np.array([e["reward"].sum() for e in eps])
    spread = max(float(np.ptp(rets)), 1.0)
    lo, hi = float(rets.min()) - 0.1 * spread, float(rets.max()) + 0.1 * spread
    if rew.max() <= 0:
        hi = min(hi, 0.0)
    return obs, nobs, act, rew, done, first, scale, P, P0, lo, hi


def fqe(eps, probs_list, n_actions, steps=8000, hidden=128, batch=256, lr=3e-4, polyak=0.02, seed=0,
        threads=None):
    """FQE of C candidates at once (C independent networks): Q_c(s, a) fitted (Huber loss) to
    ``r + (1 - done) sum_a' pi_c(a'|s') Q_c^target(s', a')`` on the logged transitions, gamma = 1, the target
    clipped to the span of the logged returns (10 % beyond; at most 0 when no logged reward is positive).
    Returns (values (C,): the mean over the logged first observations of ``sum_a pi_c(a|s0) Q_c(s0, a)``,
    q (C, N, A) on every logged observation, in the episodes' order).

    :param eps: logged episodes (:func:`episodes`; their behaviour probabilities are not used)
    :param probs_list: per candidate, its distribution over the grid, one (T, A) array per episode
    :param n_actions: the size of the grid
    :returns: (values, q, info)
    :raises ValueError: episodes :func:`check_episodes` refuses, no candidate, or distributions that do not
        match the episodes

    :param steps: gradient steps.
    :param hidden: units per hidden layer.
    :param batch: transitions per step.
    :param lr: Adam's learning rate.
    :param polyak: the target networks' averaging rate.
    :param seed: torch's seed.
    :param threads: torch threads (one by default).
    """
    from ..training import torch_threads

    check_episodes(eps, "fqe", prob=False)
    if len(probs_list) == 0:
        raise ValueError("fqe: no candidate (probs_list is empty); allowed: at least one candidate's distributions")
    for c, probs in enumerate(probs_list):
        _check_probs(eps, probs, f"fqe (candidate {c})", n_actions)

    torch_threads(threads)
    torch.manual_seed(seed)
    gen = torch.Generator().manual_seed(seed)
    C = len(probs_list)
    obs, nobs, act, rew, done, first, scale, P, P0, lo, hi = _fqe_arrays(eps, probs_list, n_actions)
    mean, std = obs_stats(obs)
    f = lambda x: torch.as_tensor(x, dtype=torch.float32)  # noqa: E731
    X, X2, Rw, D = f((obs - mean) / std), f((nobs - mean) / std), f(rew / scale), f(done)
    Ac, Pn = torch.as_tensor(act), torch.as_tensor(P)
    net = _Ensemble(C, X.shape[1], n_actions, hidden)
    tgt = _Ensemble(C, X.shape[1], n_actions, hidden)
    tgt.load_state_dict(net.state_dict())
    for p in tgt.parameters():
        p.requires_grad_(False)
    opt = torch.optim.Adam(net.parameters(), lr=lr)
    N = len(X)
    t0 = time.perf_counter()
    for _ in range(steps):
        i = torch.randint(0, N, (batch,), generator=gen)
        with torch.no_grad():
            y = (Rw[i] + (1 - D[i]) * (Pn[:, i] * tgt(X2[i])).sum(-1)).clamp(lo / scale, hi / scale)   # (C, B)
        q = net(X[i]).gather(2, Ac[i].expand(C, -1)[..., None]).squeeze(-1)
        loss = F.smooth_l1_loss(q, y, reduction="sum") / batch
        opt.zero_grad()
        loss.backward()
        opt.step()
        with torch.no_grad():
            for a, b in zip(tgt.parameters(), net.parameters()):
                a.mul_(1 - polyak).add_(b, alpha=polyak)
    with torch.no_grad():
        Q = np.clip(torch.cat([net(X[j:j + 4096]) for j in range(0, N, 4096)], 1).numpy() * scale, lo, hi)
    values = (P0 * Q[:, first]).sum(-1).mean(1)
    return values, Q, {"seconds": round(time.perf_counter() - t0, 1), "reward_scale": scale, "steps": steps,
                       "target_range": [lo, hi]}


def doubly_robust(eps, probs, Q):
    """Per-decision DR with Q (N, A) on the logged observations (episodes' order), gamma = 1.

    :param eps: logged episodes (:func:`episodes`)
    :param probs: the candidate's distribution over the grid, one (T, A) array per episode
    :param Q: (N, A) action values on the N logged decisions (FQE's, for this candidate)
    :returns: the estimate
    :raises ValueError: episodes :func:`check_episodes` refuses, distributions that do not match them, or a Q
        of another shape or with a non-finite value
    """
    check_episodes(eps, "doubly_robust")
    _check_probs(eps, probs, "doubly_robust")
    Q = np.asarray(Q)
    N = sum(len(e["action"]) for e in eps)
    if Q.ndim != 2 or len(Q) != N or not np.isfinite(Q).all():
        nonfinite = "" if np.isfinite(Q).all() else " and a non-finite value"
        raise ValueError(f"doubly_robust: Q has shape {Q.shape}{nonfinite}"
                         f"; allowed: finite values of shape ({N}, grid size), one row per logged decision")
    out, j = [], 0
    for e, p in zip(eps, probs):
        T = len(e["action"])
        q = Q[j:j + T]
        j += T
        rho = p[np.arange(T), e["action"]] / e["prob"]
        w = np.cumprod(rho)
        w_prev = np.r_[1.0, w[:-1]]
        v = (p * q).sum(1)
        qa = q[np.arange(T), e["action"]]
        out.append(float(np.sum(w * e["reward"] - (w * qa - w_prev * v))))
    return float(np.mean(out))


def coverage(probs, behaviour_probs):
    """How well the data covers a candidate: the mean over the logged decisions of the behaviour's
    probability of what the candidate would do there (1: the behaviour always did it; 1 / A: random).

    :param probs: the candidate's distributions, one (T, A) array per episode.
    :param behaviour_probs: the behaviour's, likewise.
    :returns: the coverage.
    """
    num = sum(float((p * b).sum()) for p, b in zip(probs, behaviour_probs))
    return num / sum(len(p) for p in probs)


def estimate(eps, candidates, grid, fqe_steps=8000, seed=0, behaviour=None):
    """Every estimator for every candidate ({name: policy}) from the logged episodes:
    {name: {fqe, pdis, wis, dr, ess, matched, coverage}} (coverage: :func:`coverage`, with ``behaviour``,
    the policy that made the data, replayed; NaN without it).

    :param eps: logged episodes (:func:`episodes`), checked by :func:`check_episodes` before any replay
    :param candidates: {name: policy}
    :param grid: the dose grid
    :param fqe_steps: FQE's gradient steps
    :param seed: FQE's seed
    :param behaviour: the policy that logged the data (for ``coverage``), or None
    :returns: ({name: estimates}, FQE's info)
    :raises ValueError: episodes :func:`check_episodes` refuses (empty data, a zero-length episode, a NaN
        reward, a behaviour probability outside (0, 1]), or no candidate
    """
    check_episodes(eps, "estimate")
    if not candidates:
        raise ValueError("estimate: no candidate; allowed: a mapping {name: policy} with at least one entry")
    names = list(candidates)
    probs = [replay_probs(candidates[n], eps, grid) for n in names]
    pb = replay_probs(behaviour, eps, grid) if behaviour is not None else None
    values, Q, info = fqe(eps, probs, grid.n, steps=fqe_steps, seed=seed)
    out = {}
    for c, n in enumerate(names):
        r = importance(eps, probs[c])
        r["fqe"] = float(values[c])
        r["dr"] = doubly_robust(eps, probs[c], Q[c])
        r["coverage"] = coverage(probs[c], pb) if pb is not None else float("nan")
        out[n] = r
    return out, info
