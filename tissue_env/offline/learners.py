"""Offline learners on logged transitions (:func:`tissue_env.offline.data.transitions`), in plain torch.

- ``bc``: behaviour cloning, a softmax classifier over the dose grid (cross-entropy);
- ``cql``: discrete conservative Q-learning (Kumar et al. 2020): double-DQN targets plus
  ``alpha * (logsumexp_a Q(s, a) - Q(s, a_data))``, alpha = 1;
- ``iql``: implicit Q-learning (Kostrikov et al. 2022): V by expectile regression (tau = 0.7) on the
  target critics' min, Q on ``r + gamma V(s')``, a softmax policy over the grid extracted by
  advantage-weighted regression (``exp(beta A)``, beta = 3, clipped at 100);
- ``td3bc``: TD3+BC (Fujimoto & Gu 2021) on continuous doses (sigmoid actor in [0, 1]^k, twin critics,
  ``lambda = alpha / mean|Q|`` with alpha = 2.5, target-policy noise 0.2 clipped at 0.5, actor every 2
  updates).

Every learner: observations standardised with the dataset's mean and standard deviation, rewards divided
by ``reward_scale`` (a tenth of the spread of the dataset's episode returns, at least 1), gamma 0.99,
two hidden layers of 256, Adam 3e-4, batch 256, Polyak 0.005; the hyper-parameters are the papers'
defaults, not tuned here (nothing is chosen on the test patients).  A greedy policy comes out:
``argmax`` over the grid (bc, cql, iql) or the actor's doses (td3bc).
"""
from __future__ import annotations

import time

import numpy as np
import torch
from torch import nn
from torch.nn import functional as F

from tissue_env._checks import invalid

LEARNERS = ("bc", "cql", "iql", "td3bc")
HYPER = {"hidden": 256, "lr": 3e-4, "batch": 256, "gamma": 0.99, "polyak": 0.005, "cql_alpha": 1.0,
         "iql_tau": 0.7, "iql_beta": 3.0, "iql_clip": 100.0, "td3_alpha": 2.5, "td3_noise": 0.2,
         "td3_clip": 0.5, "td3_delay": 2}


FIELDS = ("obs", "next_obs", "action", "doses", "reward", "done", "episode")   # what :func:`fit` reads


def _first_bad(name, x, ok, allowed, where):
    """ValueError naming ``where``, the field ``name``, the first entry of ``x`` (rows: transitions) where
    ``ok`` is False, its value and what is ``allowed``; nothing if every entry is ok."""
    bad = ~np.asarray(ok)
    if not bad.any():
        return
    flat = int(np.flatnonzero(bad.reshape(len(bad), -1).any(1))[0]) if bad.ndim else 0
    at = f"transition {flat}"
    v = x[flat]
    if np.ndim(v):
        col = int(np.flatnonzero(bad[flat].ravel())[0])
        at += f", column {col}"
        v = np.ravel(v)[col]
    v = v.item() if isinstance(v, np.generic) else v
    raise ValueError(f"{where}: data[{name!r}] has {int(bad.reshape(len(bad), -1).any(1).sum())} bad "
                     f"transition(s), the first at {at}: {v!r}; allowed: {allowed}")


def check_data(data, n_actions, k, where="fit"):
    """Refuse transitions a learner cannot train on, before any training (a NaN reward or observation made
    every weight NaN; empty data failed inside numpy): ``ValueError`` naming the field, the index of the first
    bad transition (and column), its value and what is allowed.

    :param data: the transitions, as :func:`tissue_env.offline.data.transitions` returns them (a mapping with
        the arrays ``obs``, ``next_obs``, ``action``, ``doses``, ``reward``, ``done``, ``episode``)
    :param n_actions: the size of the dose grid (``action`` must index it)
    :param k: doses per action (``doses`` has ``k`` columns)
    :param where: the caller's name, for the message
    :returns: None
    :raises ValueError: a field missing, empty data, lengths that differ, a non-finite observation, dose or
        reward, a dose outside [0, 1], an action index outside the grid, or a negative episode index
    """
    if not hasattr(data, "keys"):
        raise invalid(f"{where}: data", data,
                      f"a mapping of arrays {list(FIELDS)} (tissue_env.offline.data.transitions)", width=60,
                      why=f"a {type(data).__name__}")
    missing = [f for f in FIELDS if f not in data]
    if missing:
        raise ValueError(f"{where}: data has no field(s) {missing}; allowed: a mapping with {list(FIELDS)} "
                         f"(tissue_env.offline.data.transitions)")
    arr = {}
    for f in FIELDS:
        try:
            arr[f] = np.asarray(data[f])
        except (TypeError, ValueError) as e:
            raise ValueError(f"{where}: data[{f!r}] is not an array ({e}); allowed: an array with one row per "
                             f"transition") from None
        if arr[f].ndim == 0:
            raise ValueError(f"{where}: data[{f!r}] is a scalar; allowed: an array with one row per transition")
    n = len(arr["reward"])
    if n == 0:
        raise ValueError(f"{where}: data['reward'] is empty (0 transitions); allowed: at least one transition")
    lens = {f: len(a) for f, a in arr.items()}
    if len(set(lens.values())) > 1:
        raise ValueError(f"{where}: the fields have different lengths {lens}; allowed: one row per transition in "
                         f"every field")
    for f in ("obs", "next_obs", "doses", "reward"):
        a = arr[f]
        if a.dtype.kind not in "biuf":
            raise ValueError(f"{where}: data[{f!r}] has dtype {a.dtype}; allowed: real numbers")
    if arr["obs"].ndim != 2 or arr["next_obs"].shape != arr["obs"].shape:
        raise ValueError(f"{where}: data['obs'] has shape {arr['obs'].shape} and data['next_obs'] "
                         f"{arr['next_obs'].shape}; allowed: both (transitions, observation size)")
    for f in ("obs", "next_obs", "reward"):
        _first_bad(f, arr[f], np.isfinite(arr[f]), "finite numbers", where)
    d = arr["doses"].reshape(n, -1) if arr["doses"].size == n * k else None
    if d is None:
        raise ValueError(f"{where}: data['doses'] has shape {arr['doses'].shape}; allowed: {k} dose(s) per "
                         f"transition ({n} transitions)")
    _first_bad("doses", d, np.isfinite(d) & (d >= 0) & (d <= 1), "finite doses in [0, 1]", where)
    for f, hi in (("action", n_actions), ("episode", None)):
        a = arr[f]
        if a.dtype.kind not in "biu" or a.ndim != 1:
            raise ValueError(f"{where}: data[{f!r}] has dtype {a.dtype} and shape {a.shape}; allowed: one "
                             f"integer per transition")
        ok = a >= 0 if hi is None else (a >= 0) & (a < hi)
        _first_bad(f, a, ok, "integers >= 0" if hi is None else f"grid indices in [0, {hi - 1}]", where)


def mlp(n_in, n_out, hidden=256, layers=2):
    """A ReLU multilayer perceptron.

    :param n_in: inputs.
    :param n_out: outputs.
    :param hidden: units per hidden layer.
    :param layers: hidden layers.
    :returns: the ``nn.Sequential``.
    """
    dims = [n_in] + [hidden] * layers
    mods = []
    for a, b in zip(dims[:-1], dims[1:]):
        mods += [nn.Linear(a, b), nn.ReLU()]
    mods.append(nn.Linear(dims[-1], n_out))
    return nn.Sequential(*mods)


def obs_stats(obs):
    """Per-feature mean and standard deviation of the observations (a constant feature's std is 1, so that
    it passes unchanged).

    :param obs: an (n, d) array.
    :returns: ``(mean, std)``, float32 arrays of d.
    """
    mean = obs.mean(0)
    std = obs.std(0)
    std = np.where(std > 1e-6, std, 1.0)
    return mean.astype(np.float32), std.astype(np.float32)


def reward_scale(data):
    """The factor rewards are divided by: a tenth of the span of the logged episode returns, at least 1.

    :param data: transitions with ``episode`` and ``reward``.
    :returns: the scale.
    """
    rets = np.bincount(data["episode"], weights=data["reward"])
    return float(max(1.0, (rets.max() - rets.min()) / 10.0))


class _Tensors:
    def __init__(self, data, mean, std, scale, k):
        f = lambda x: torch.as_tensor(x, dtype=torch.float32)  # noqa: E731
        self.obs = f((data["obs"] - mean) / std)
        self.next_obs = f((data["next_obs"] - mean) / std)
        self.action = torch.as_tensor(data["action"], dtype=torch.int64)
        self.doses = f(np.asarray(data["doses"]).reshape(-1, k))
        self.reward = f(data["reward"] / scale)
        self.done = f(data["done"].astype(np.float32))
        self.n = len(self.obs)

    def sample(self, gen, batch):
        i = torch.randint(0, self.n, (batch,), generator=gen)
        return self.obs[i], self.action[i], self.doses[i], self.reward[i], self.next_obs[i], self.done[i]


def _polyak(target, source, tau):
    with torch.no_grad():
        for t, s in zip(target.parameters(), source.parameters()):
            t.mul_(1 - tau).add_(s, alpha=tau)


def _copy(net):
    import copy

    c = copy.deepcopy(net)
    for p in c.parameters():
        p.requires_grad_(False)
    return c


def fit(learner, data, n_actions, k, steps=20000, seed=0, hyper=None, log_every=1000, threads=None):
    """Train ``learner`` on ``data``.

    :param learner: one of :data:`LEARNERS`
    :param data: logged transitions (:func:`tissue_env.offline.data.transitions`), checked by
        :func:`check_data` before anything is trained
    :param n_actions: the size of the dose grid
    :param k: doses per action
    :param steps: gradient steps
    :param seed: torch's seed (weights and batches)
    :param hyper: overrides of :data:`HYPER`
    :param log_every: a loss record every this many steps
    :param threads: torch threads (one by default)
    :returns: ``(networks: {name: module}, meta)`` where meta has obs_mean, obs_std, reward_scale, the
        hyper-parameters and the loss log
    :raises ValueError: an unknown learner, ``steps`` < 1, or data :func:`check_data` refuses (empty, a
        non-finite reward, observation or dose, ...), naming the field and the first bad transition
    """
    if learner not in LEARNERS:
        raise invalid("learner", learner, f"{list(LEARNERS)}")
    if isinstance(steps, bool) or not isinstance(steps, (int, np.integer)) or steps < 1:
        raise invalid("steps", steps, "an integer >= 1")
    check_data(data, n_actions, k)
    h = dict(HYPER, **(hyper or {}))
    from ..training import torch_threads

    n_threads = torch_threads(threads)   # one by default: the workers beside it keep their cores
    torch.manual_seed(seed)
    gen = torch.Generator().manual_seed(seed)
    mean, std = obs_stats(data["obs"])
    scale = reward_scale(data)
    T = _Tensors(data, mean, std, scale, k)
    d = T.obs.shape[1]
    t0 = time.perf_counter()
    nets, log = _FIT[learner](T, gen, d, n_actions, k, h, steps, log_every)
    meta = {"obs_mean": mean.tolist(), "obs_std": std.tolist(), "reward_scale": scale, "hyper": h,
            "steps": steps, "seed": seed, "log": log, "seconds": round(time.perf_counter() - t0, 1),
            "n_transitions": T.n, "n_actions": n_actions, "k": k, "obs_dim": d, "torch_threads": n_threads}
    return nets, meta


def _fit_bc(T, gen, d, n_actions, k, h, steps, log_every):
    """Behaviour cloning: cross-entropy of a policy over the dose grid on the logged grid actions.

    :returns: ``({"policy": net}, loss log)`` (the other learners' helpers take and return the same).
    """
    pi = mlp(d, n_actions, h["hidden"])
    opt = torch.optim.Adam(pi.parameters(), lr=h["lr"])
    log = []
    for it in range(steps):
        o, a, *_ = T.sample(gen, h["batch"])
        loss = F.cross_entropy(pi(o), a)
        opt.zero_grad()
        loss.backward()
        opt.step()
        if (it + 1) % log_every == 0:
            log.append({"step": it + 1, "loss": float(loss.detach())})
    return {"policy": pi}, log


def _fit_cql(T, gen, d, n_actions, k, h, steps, log_every):
    """Conservative Q-learning on the grid: double-DQN targets (Huber) plus ``cql_alpha`` x the gap between
    the logsumexp of the Q-values and the logged action's, a Polyak-averaged target network."""
    q = mlp(d, n_actions, h["hidden"])
    qt = _copy(q)
    opt = torch.optim.Adam(q.parameters(), lr=h["lr"])
    g, log = h["gamma"], []
    for it in range(steps):
        o, a, _, r, o2, dn = T.sample(gen, h["batch"])
        with torch.no_grad():
            a2 = q(o2).argmax(1, keepdim=True)
            y = r + g * (1 - dn) * qt(o2).gather(1, a2).squeeze(1)
        qs = q(o)
        qa = qs.gather(1, a[:, None]).squeeze(1)
        td = F.smooth_l1_loss(qa, y)
        cons = (torch.logsumexp(qs, 1) - qa).mean()
        loss = td + h["cql_alpha"] * cons
        opt.zero_grad()
        loss.backward()
        opt.step()
        _polyak(qt, q, h["polyak"])
        if (it + 1) % log_every == 0:
            log.append({"step": it + 1, "td": float(td.detach()), "conservative": float(cons.detach())})
    return {"q": q}, log


def _fit_iql(T, gen, d, n_actions, k, h, steps, log_every):
    """Implicit Q-learning: expectile regression of V on the twin target Qs (``iql_tau``), Q on r + gamma V,
    and advantage-weighted regression of the grid policy (``iql_beta``, weights clipped at ``iql_clip``)."""
    H = h["hidden"]
    q1, q2, v, pi = mlp(d, n_actions, H), mlp(d, n_actions, H), mlp(d, 1, H), mlp(d, n_actions, H)
    q1t, q2t = _copy(q1), _copy(q2)
    oq = torch.optim.Adam(list(q1.parameters()) + list(q2.parameters()), lr=h["lr"])
    ov = torch.optim.Adam(v.parameters(), lr=h["lr"])
    op = torch.optim.Adam(pi.parameters(), lr=h["lr"])
    tau, g, log = h["iql_tau"], h["gamma"], []
    for it in range(steps):
        o, a, _, r, o2, dn = T.sample(gen, h["batch"])
        with torch.no_grad():
            qmin = torch.min(q1t(o), q2t(o)).gather(1, a[:, None]).squeeze(1)
        u = qmin - v(o).squeeze(1)
        lv = (torch.abs(tau - (u < 0).float()) * u ** 2).mean()
        ov.zero_grad()
        lv.backward()
        ov.step()
        with torch.no_grad():
            y = r + g * (1 - dn) * v(o2).squeeze(1)
            adv = qmin - v(o).squeeze(1)
            w = torch.clamp(torch.exp(h["iql_beta"] * adv), max=h["iql_clip"])
        lq = F.mse_loss(q1(o).gather(1, a[:, None]).squeeze(1), y) + \
            F.mse_loss(q2(o).gather(1, a[:, None]).squeeze(1), y)
        oq.zero_grad()
        lq.backward()
        oq.step()
        lp = -(w * F.log_softmax(pi(o), 1).gather(1, a[:, None]).squeeze(1)).mean()
        op.zero_grad()
        lp.backward()
        op.step()
        _polyak(q1t, q1, h["polyak"])
        _polyak(q2t, q2, h["polyak"])
        if (it + 1) % log_every == 0:
            log.append({"step": it + 1, "v": float(lv.detach()), "q": float(lq.detach()),
                        "policy": float(lp.detach())})
    return {"policy": pi, "q1": q1, "v": v}, log


def _fit_td3bc(T, gen, d, n_actions, k, h, steps, log_every):
    """TD3+BC on the continuous doses: twin critics with clipped target noise, a delayed actor maximising
    lambda Q minus the squared distance to the logged doses (lambda = ``td3_alpha`` / mean |Q|)."""
    H, g, log = h["hidden"], h["gamma"], []
    actor = nn.Sequential(mlp(d, k, H), nn.Sigmoid())
    c1, c2 = mlp(d + k, 1, H), mlp(d + k, 1, H)
    at, c1t, c2t = _copy(actor), _copy(c1), _copy(c2)
    oa = torch.optim.Adam(actor.parameters(), lr=h["lr"])
    oc = torch.optim.Adam(list(c1.parameters()) + list(c2.parameters()), lr=h["lr"])
    for it in range(steps):
        o, _, x, r, o2, dn = T.sample(gen, h["batch"])
        with torch.no_grad():
            noise = (torch.randn(x.shape, generator=gen) * h["td3_noise"]).clamp(-h["td3_clip"], h["td3_clip"])
            x2 = (at(o2) + noise).clamp(0.0, 1.0)
            s2 = torch.cat([o2, x2], 1)
            y = r + g * (1 - dn) * torch.min(c1t(s2), c2t(s2)).squeeze(1)
        s = torch.cat([o, x], 1)
        lc = F.mse_loss(c1(s).squeeze(1), y) + F.mse_loss(c2(s).squeeze(1), y)
        oc.zero_grad()
        lc.backward()
        oc.step()
        if it % h["td3_delay"] == 0:
            pa = actor(o)
            qv = c1(torch.cat([o, pa], 1))
            lam = h["td3_alpha"] / qv.abs().mean().detach().clamp(min=1e-6)
            la = -lam * qv.mean() + F.mse_loss(pa, x)
            oa.zero_grad()
            la.backward()
            oa.step()
            _polyak(at, actor, h["polyak"])
            _polyak(c1t, c1, h["polyak"])
            _polyak(c2t, c2, h["polyak"])
        if (it + 1) % log_every == 0:
            log.append({"step": it + 1, "critic": float(lc.detach()), "actor": float(la.detach())})
    return {"actor": actor, "q1": c1}, log


_FIT = {"bc": _fit_bc, "cql": _fit_cql, "iql": _fit_iql, "td3bc": _fit_td3bc}


def build(learner, obs_dim, n_actions, k, hidden=256):
    """Empty networks of a learner's policy (what :func:`policy_net` reads), for loading saved weights.

    :param learner: one of :data:`LEARNERS`.
    :param obs_dim: the observation's size.
    :param n_actions: the size of the dose grid.
    :param k: doses per action.
    :param hidden: units per hidden layer.
    :returns: ``{name: module}``.
    :raises ValueError: an unknown learner.
    """
    if learner in ("bc", "iql"):
        return {"policy": mlp(obs_dim, n_actions, hidden)}
    if learner == "cql":
        return {"q": mlp(obs_dim, n_actions, hidden)}
    if learner == "td3bc":
        return {"actor": nn.Sequential(mlp(obs_dim, k, hidden), nn.Sigmoid())}
    raise invalid("learner", learner, f"{list(LEARNERS)}")


def policy_net(learner, nets):
    """The network a learner acts with: its Q-network (cql), actor (td3bc) or policy (bc, iql).

    :param learner: one of :data:`LEARNERS`.
    :param nets: the learner's networks (:func:`fit` or :func:`build`).
    :returns: the module.
    """
    return nets["q"] if learner == "cql" else nets["actor"] if learner == "td3bc" else nets["policy"]

