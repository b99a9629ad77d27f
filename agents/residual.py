"""Residual learning on a reference policy: a learned correction added to the
reference's doses.

A residual agent acts as ``doses = clip(base(obs) + scale * a, 0, 1)``: the
base is a scripted agent (the task's reference, ``agents.reference_policy``)
and ``a`` in ``[-1, 1]^k`` comes from a learned policy that sees the env's
observation with the base's doses appended.  A policy that outputs zero is the
reference itself.  An SB3 policy's untrained output is small but not zero (its
action layer starts with gain 0.01: about 0.01 in dose), so the validation
curve's first point measures the reference nudged; :func:`zero_correction`
starts the action layer at zero, so that the first point is the reference
exactly and a choice of checkpoint on validation patients can keep it
(Silver et al. 2018, "Residual policy learning"; Johannink et al. 2019).  On
collateral the nudge matters: results/replicates_test_others.md.  The
ceiling study (``studies.benchmark.ceiling``) says where there is room above the
reference: the residual is how the benchmark's learners go after it.

:class:`ResidualEnv` is the env the learner trains in (Gymnasium wrapper:
action ``a``, observation + base doses); :class:`ResidualAgent` is the same map
as an agent for evaluation (SB3's ``predict`` on the env's own observations);
:func:`load_residual` reads a trained one (``final.zip`` + ``final.json``).
Both keep the base's memory per episode: the base sees exactly the
observations it would see acting alone.
"""
from __future__ import annotations

import json
from pathlib import Path

import gymnasium as gym
import numpy as np

from tissue_env._checks import invalid
from tissue_env.envs.codec import ActionCodec

from .base import Agent


def _scale(scale):
    if isinstance(scale, bool) or not isinstance(scale, (int, float)) or not (0.0 < float(scale) <= 1.0):
        raise invalid("scale", scale, "a real number in (0, 1]")
    return float(scale)


def base_doses(base: Agent, obs, memory):
    """The base agent's doses for one observation, its memory passed in and out.

    :param base: a scripted agent (:class:`agents.base.Agent`).
    :param obs: one observation vector of the base's config.
    :param memory: the base's memory from the previous step of this episode (None at its start).
    :returns: ``(doses in [0, 1] per therapy, the base's new memory)``.
    """
    base._state = memory
    d = np.clip(np.asarray(base.doses(np.asarray(obs, np.float64)), np.float64), 0.0, 1.0)
    return d, base._state


def combine(base, action, scale):
    """The doses a residual action gives: ``clip(base + scale * clip(action, -1, 1), 0, 1)``.

    :param base: the base's doses (k,).
    :param action: the learned correction (k,), not finite entries refused.
    :param scale: the correction's reach in dose units, in (0, 1].
    :returns: the doses (k,).
    :raises ValueError: for an action of another shape or not finite.
    """
    a = np.asarray(action, np.float64).reshape(-1)
    if a.shape != np.shape(base) or not np.all(np.isfinite(a)):
        raise invalid("residual action", action, f"{len(base)} finite numbers in [-1, 1]")
    return np.clip(np.asarray(base) + scale * np.clip(a, -1.0, 1.0), 0.0, 1.0)


def zero_correction(model):
    """Start a residual learner at its base policy exactly: the action layer's weights and bias set to zero, so
    that the deterministic correction is 0 for every observation until the first update (the gradient still
    reaches that layer, so learning is not blocked).

    :param model: an SB3 on-policy model with a Gaussian policy (``model.policy.action_net``, e.g. PPO's).
    :returns: the model, changed in place.
    :raises ValueError: for a model without an ``action_net`` layer.
    """
    import torch

    net = getattr(getattr(model, "policy", None), "action_net", None)
    if net is None or not hasattr(net, "weight"):
        raise invalid("model", model, "an SB3 model whose policy has an action_net layer (PPO, A2C)")
    with torch.no_grad():
        net.weight.zero_()
        if net.bias is not None:
            net.bias.zero_()
    return model


class ResidualEnv(gym.Wrapper):
    """The env a residual learner trains in: its action is the correction ``a`` in ``[-1, 1]^k``, its
    observation the env's with the base's doses appended (k entries in [0, 1]).

    :param env: a therapy env (vector observation) or a wrapper of one (a Monitor keeps logging its returns).
    :param base: ``base(config) -> Agent``, e.g. ``lambda cfg: reference_policy(task, cfg)``; built once.
    :param scale: the correction's reach in dose units, in (0, 1].
    :raises ValueError: for a scale outside (0, 1] or an env whose observation is not a vector.
    """

    def __init__(self, env, base, scale=1.0):
        super().__init__(env)
        self.scale = _scale(scale)
        cfg = env.unwrapped.config
        self.base = base(cfg)
        self.codec = ActionCodec(cfg)
        inner = env.observation_space
        if not isinstance(inner, gym.spaces.Box) or len(inner.shape) != 1:
            raise ValueError(f"ResidualEnv needs a vector observation; the env's is {inner}")
        k = self.base.k
        self.action_space = gym.spaces.Box(-1.0, 1.0, (k,), np.float32)
        self.observation_space = gym.spaces.Box(np.concatenate([inner.low, np.zeros(k)]).astype(np.float32),
                                                np.concatenate([inner.high, np.ones(k)]).astype(np.float32),
                                                dtype=np.float32)
        self._memory, self._doses = None, np.zeros(k)

    def _observe(self, obs):
        self._doses, self._memory = base_doses(self.base, obs, self._memory)
        return np.concatenate([obs, self._doses]).astype(np.float32)

    def reset(self, **kwargs):
        obs, info = self.env.reset(**kwargs)
        self._memory = None
        return self._observe(obs), info

    def step(self, action):
        doses = combine(self._doses, action, self.scale)
        obs, reward, terminated, truncated, info = self.env.step(self.codec.action(doses))
        info = dict(info, base_doses=self._doses.copy(), doses_given=doses)
        return self._observe(obs), reward, terminated, truncated, info


class ResidualAgent(Agent):
    """A residual policy as an agent: ``doses = clip(base(obs) + scale * policy(obs, base doses), 0, 1)``.

    :param config: the env's TherapyConfig.
    :param policy: anything with SB3's ``predict`` on the residual observation (the env's + k base doses),
        e.g. an SB3 model or :class:`~tissue_env.evaluation.NormalizedObservations` around one.
    :param base: ``base(config) -> Agent`` (the reference policy of the task, say).
    :param scale: the correction's reach in dose units, in (0, 1].
    :raises ValueError: for a scale outside (0, 1].
    """

    name = "residual"

    def __init__(self, config, policy, base, scale=1.0):
        super().__init__(config)
        self.policy, self.base, self.scale = policy, base(config), _scale(scale)

    def doses(self, obs):
        """The base's doses corrected by the policy's (deterministic) action.

        :param obs: one observation vector.
        :returns: one dose per therapy, in [0, 1].
        """
        st = self._state or {"base": None}
        d, st["base"] = base_doses(self.base, obs, st["base"])
        self._state = st
        a, _ = self.policy.predict(np.concatenate([obs, d]).astype(np.float32), deterministic=True)
        return combine(d, a, self.scale)


def reference_base(task_id, **options):
    """The base of the benchmark's residual agents: the task's reference policy (``options`` its settings).

    :param task_id: a registered id of a task with a reference policy.
    :param options: options of the reference agent's constructor.
    :returns: ``base(config) -> Agent``.
    """
    from .reference import reference_policy

    return lambda cfg: reference_policy(task_id, cfg, **options)


def load_residual(path, config=None):
    """A trained residual agent: its folder's ``final.zip`` and ``final.json`` (``residual``: the base's
    task and options and the scale; ``obs_norm``: the frozen observation statistics).

    Trust: ``final.zip`` is an SB3 zip (cloudpickle inside, which runs code when loaded): load only the
    package's own models or ones you trust (docs/trust.md).  ``final.json`` is read as JSON and checked.

    :param path: the model's folder.
    :param config: the env's TherapyConfig (None: the registered env's of ``final.json``).
    :returns: the :class:`ResidualAgent`.
    :raises ValueError: for a folder without those files, or a ``final.json`` without a valid ``residual`` entry.
    """
    from stable_baselines3 import PPO

    from tissue_env.envs.therapy_env import make_registered
    from tissue_env.evaluation import NormalizedObservations

    p = Path(path)
    fj, zp = p / "final.json", p / "final.zip"
    if not fj.is_file() or not zp.is_file():
        raise ValueError(f"{p}: a residual model's folder needs final.json and final.zip")
    try:
        meta = json.loads(fj.read_text())
        res = meta["residual"]
        task, scale, options = str(res["task"]), res["scale"], dict(res.get("options") or {})
    except (ValueError, KeyError, TypeError, AttributeError) as e:
        raise ValueError(f"{fj}: not a residual model's final.json ({type(e).__name__}: {e})") from None
    cfg = config if config is not None else make_registered(task).unwrapped.config
    model = PPO.load(zp, device="cpu")
    policy = model if meta.get("obs_norm") is None else NormalizedObservations(model, **meta["obs_norm"])
    return ResidualAgent(cfg, policy, reference_base(task, **options), scale)
