"""``TherapyVectorEnv``: several therapy episodes stepped in parallel lanes.

The envs are dealt over ``workers`` lanes (default: one per usable CPU, at
most ``num_envs``); env i runs on lane ``i % workers``.  Lane 0 is the
calling process itself, which steps its share instead of waiting idle;
lanes 1, 2, ... are worker processes (``backend="processes"``, the default)
or threads of this process (``backend="threads"``, also what a daemonic
process, which may not start children, gets).  It is the
``vector_entry_point`` of every registered id: ``gymnasium.make_vec(id,
num_envs)`` builds it by default (``vectorization_mode="sync"`` /
``"async"`` still give Gymnasium's).

Why processes, shared memory and polling (``python -m studies.speed.bench_env``,
results/bench_env.md): on a 2-core VM an env step is ~1.5 ms, and what costs
a vector step more than its share is the Python parts of two envs taking
turns on one GIL (the threads backend), waking a process that sleeps in the
kernel and moving the messages (the file lists a no-work round trip through
shared memory, a polled pipe and a sleeping pipe).  So a lane's
command and reply go through shared memory (x86; a pipe elsewhere), and a
side that waits checks for ``spin`` seconds (default 5 ms: longer than an
env step and than a small policy's forward pass between steps) before it
sleeps on the pipe, to be woken by a doorbell; after a long pause (a policy
update) a step costs one slow wake.  ``spin=0`` sleeps at once.

Same spaces, rewards and infos as :class:`TherapyEnv`; autoreset modes as
Gymnasium's ``SyncVectorEnv`` (``autoreset_mode=``, an ``AutoresetMode`` or
its value): NEXT_STEP by default (the step after an episode ends resets that
env and returns reward 0), SAME_STEP (an env that ends is reset in the same
step; its last observation and info in ``info["final_obs"]`` and
``info["final_info"]``), DISABLED (an env that ended must be reset with
``reset(options={"reset_mask": mask})`` before it steps again; the mask
works in every mode); tests/test_clients.py checks each against
``SyncVectorEnv`` bitwise.  ``reset(seed=s)`` seeds env i with
``s + i`` (or a list of seeds), so env i reproduces ``TherapyEnv`` reset with
that seed bitwise, whatever the backend or lane count.  Episodes time out at
``max_episode_steps`` (the registered horizon) with ``truncated = True``.
``channel="pipe"`` forces the pipe on x86 too (benchmarks compare the two).
Actions are validated in the calling process before any env moves.  A worker
that dies or fails raises ``RuntimeError`` naming its lane, pid and envs;
so does one that does not answer within ``timeout`` seconds (default
``STEP_TIMEOUT``; a stopped or hung worker, e.g. SIGSTOP); the vector env is
then unusable (close it).  ``close()`` asks each worker to exit, then sends
SIGTERM, then SIGKILL (which also ends a stopped worker); at interpreter exit
the workers of vector envs never closed are ended the same way.
"""
from __future__ import annotations

import multiprocessing as mp

import numpy as np
from gymnasium.vector import AutoresetMode, VectorEnv
from gymnasium.vector.utils import batch_space

from tissue_env._checks import invalid

from .config import TherapyConfig
from .lanes import SPIN, STEP_TIMEOUT, Group, ProcessLane, ThreadLane
from .therapy_env import TherapyEnv, _is_seed
from .vector_options import (  # noqa: F401  (BACKENDS, VECTOR_OPTIONS: importable from here as before)
    BACKENDS,
    VECTOR_OPTIONS,
    check_options,
    check_reset_mask,
    check_seeds,
)


def _stack(arrays):
    """``np.stack`` for arrays of one shape, in ~1 us instead of ~4.6 (np.array
    of equal-shape arrays stacks them; a ragged batch raises)."""
    return np.array(list(arrays))


class TherapyVectorEnv(VectorEnv):
    """Several :class:`TherapyEnv` episodes stepped in parallel lanes
    (the module docstring explains the lanes, the channel and the faults).

    ## Description
    ``num_envs`` copies of one configuration; env i runs on lane ``i %
    workers`` (lane 0: this process; the others: worker processes or
    threads).  The registered ids' ``vector_entry_point``:
    ``gymnasium.make_vec(id, num_envs)`` builds it.

    ## Action Space
    ``batch_space`` of the single env's (one action per env), validated as a
    batch by the env's codec before any env moves.

    ## Observation Space
    ``batch_space`` of the single env's; a fresh array every step.

    ## Rewards
    The single env's, per env (float64 array).

    ## Starting State
    ``reset(seed=s)`` seeds env i with ``s + i`` (or a list of seeds): env i
    is then bitwise :class:`TherapyEnv` reset with that seed, whatever the
    backend or lane count.

    ## Episode End
    Per env as :class:`TherapyEnv`; ``autoreset_mode`` NEXT_STEP (default:
    the step after an end resets that env and returns reward 0), SAME_STEP
    or DISABLED, as Gymnasium's vector envs (``reset(options={"reset_mask":
    mask})`` resets some envs); ``max_episode_steps`` truncates.  Lane
    pool for custom loops (no autoreset): :meth:`run_each`,
    :meth:`step_reset`, :meth:`reset_each`.

    ## Arguments
    ``TherapyVectorEnv(num_envs=2, config=None, preset=..., render_mode=None,
    max_episode_steps=None, workers=None, backend="processes", spin=SPIN,
    context=None, timeout=STEP_TIMEOUT, channel=None,
    autoreset_mode=AutoresetMode.NEXT_STEP, **overrides)``; ``overrides``:
    TherapyConfig fields.  Through ``gymnasium.make_vec(id, num_envs,
    **options)`` (Gymnasium passes a vector entry point its options as plain
    keyword arguments and refuses ``vector_kwargs`` and ``wrappers`` for it;
    :func:`tissue_env.make_vec` takes them as ``gymnasium.make_vec`` does).

    ## Version History
    - v0: processes with a shared-memory channel, threads backend, the lane pool.

    :param num_envs: the number of envs (an integer >= 1).
    :param config: a :class:`~tissue_env.envs.TherapyConfig`, or None (``preset`` decides).
    :param preset: a registered id or preset name (without ``config``).
    :param render_mode: None or ``"rgb_array"`` (:meth:`render` returns one frame per env).
    :param max_episode_steps: None, or the steps after which an episode is truncated.
    :param workers: the lanes (None: one per usable CPU, at most ``num_envs``).
    :param backend: ``"processes"`` or ``"threads"``.
    :param spin: seconds a waiting side polls before it sleeps, in [0, 1].
    :param context: the multiprocessing start method of the workers (None: the default).
    :param timeout: None, or the seconds a worker may take to answer before the vector env gives up on it.
    :param channel: None (shared memory on x86, else a pipe), ``"shm"`` or ``"pipe"``.
    :param autoreset_mode: an ``AutoresetMode`` or its value.
    :param overrides: TherapyConfig fields (and ``fidelity`` with a preset).
    :raises ValueError: naming the first invalid option or field, before any worker starts.
    :raises RuntimeError: when a worker fails to start.
    """

    metadata = {"render_modes": ["rgb_array"], "render_fps": 10, "autoreset_mode": AutoresetMode.NEXT_STEP}

    def __init__(self, num_envs=2, config: TherapyConfig | None = None, preset="tissue_env/Therapy-v0",
                 render_mode=None, max_episode_steps=None, workers=None, backend="processes", spin=SPIN,
                 context=None, timeout=STEP_TIMEOUT, channel=None, autoreset_mode=AutoresetMode.NEXT_STEP,
                 **overrides):
        from .therapy_env import make_registered

        self._lanes = []
        autoreset_mode, workers, spin, timeout = check_options(
            num_envs, config, overrides, autoreset_mode, workers, backend, channel, render_mode, spin, timeout)
        # the first env validates the configuration here, before any worker starts
        first = (TherapyEnv(config, render_mode=render_mode, **overrides) if config is not None
                 else make_registered(preset, render_mode=render_mode, **overrides))
        if backend == "processes" and mp.current_process().daemon:
            backend = "threads"  # a daemonic process (e.g. a multiprocessing pool's) may not start children
        self.config = first.config
        self.num_envs = num_envs
        self.workers = workers
        self.backend = backend
        self.render_mode = render_mode
        self.max_episode_steps = max_episode_steps
        self.autoreset_mode = autoreset_mode
        self.metadata = {**self.metadata, "autoreset_mode": autoreset_mode}
        self.single_observation_space = first.observation_space
        self.single_action_space = first.action_space
        self.observation_space = batch_space(self.single_observation_space, num_envs)
        self.action_space = batch_space(self.single_action_space, num_envs)
        self._start_lanes(first, context, channel, spin, timeout)
        self._autoreset = [False] * num_envs  # env i's episode ended on the last step: reset it on the next
        self._elapsed = [0] * num_envs         # steps in env i's current episode
        self._obs = [None] * num_envs          # env i's latest observation (what a masked reset leaves alone)
        self._broken = None

    # ------------------------------------------------------------- lanes
    def _start_lanes(self, first, context, channel, spin, timeout):
        """Start lanes 1, 2, ... (worker processes or threads) and build lane 0's envs here, ``first`` among them;
        a failure stops every lane already started."""
        cfg, render_mode = self.config, self.render_mode
        self._lane_envs = [list(range(j, self.num_envs, self.workers)) for j in range(self.workers)]
        self.worker_pids = []
        try:
            if self.backend == "processes":
                ctx = mp.get_context(context)
                for j in range(1, self.workers):  # start the workers first: they build their envs meanwhile
                    self._lanes.append(ProcessLane(ctx, j, self._lane_envs[j], cfg, render_mode, spin, timeout,
                                                    shm=None if channel is None else channel == "shm"))
            else:
                for j in range(1, self.workers):
                    self._lanes.append(ThreadLane(j, self._lane_envs[j], cfg, render_mode))
            self._local = Group([first] + [TherapyEnv(cfg, render_mode=render_mode)
                                            for _ in self._lane_envs[0][1:]])
            if self.backend == "processes":
                self.worker_pids = [lane.result() for lane in self._lanes]
        except BaseException:
            self._stop_lanes()
            raise

    def _run(self, cmd, lane_arg):
        """Run ``cmd`` on every lane, the calling process taking lane 0;
        ``lane_arg(env_ids)`` makes a lane's argument.  Results in env order."""
        if self._broken is not None:
            raise RuntimeError(f"this vector env is unusable after an earlier failure ({self._broken}); close it")
        if self.closed:
            raise RuntimeError("the vector env is closed")
        try:
            for lane, ids in zip(self._lanes, self._lane_envs[1:]):
                lane.submit(cmd, lane_arg(ids))
            per_lane = [self._local.run(cmd, lane_arg(self._lane_envs[0]))]
            per_lane += [lane.result() for lane in self._lanes]
        except BaseException as e:  # a lane failed, or e.g. Ctrl-C left a reply in flight: lanes out of step
            self._broken = (str(e).splitlines() or [type(e).__name__])[0]
            raise
        out = [None] * self.num_envs
        for ids, res in zip(self._lane_envs, per_lane):
            for i, r in zip(ids, res):
                out[i] = r
        return out

    def _stop_lanes(self):
        for lane in self._lanes:
            try:
                lane.stop()
            except Exception:  # closing must not raise over a worker that is already gone
                pass
        self._lanes = []

    # ----------------------------------------------------------- gym API
    def _seeds(self, seed, where="seed"):
        """``reset``'s ``seed`` as one seed (or None) per env (:func:`.vector_options.check_seeds`)."""
        return check_seeds(seed, self.num_envs, where)

    def reset(self, *, seed=None, options=None):
        """Reset every env, or with ``options["reset_mask"]`` the envs it marks.

        :param seed: None, an integer >= 0 (env i gets ``seed + i``), or one entry (None or an integer >= 0)
            per env.
        :param options: None, or ``{"reset_mask": mask}`` (a numpy bool array, one entry per env), the rest
            handed to each env's reset.
        :returns: ``(observations, infos)``, batched.
        :raises ValueError: for an invalid seed or mask (the vector env stays usable).
        :raises RuntimeError: when a worker fails (the vector env is then unusable).
        """
        seeds = self._seeds(seed)
        if options is not None and "reset_mask" in options:
            options = dict(options)
            mask = self._reset_mask(options.pop("reset_mask"))
            res = self.run_each([("reset", seeds[i]) if m else None for i, m in enumerate(mask)])
            infos = {}
            for i, r in enumerate(res):
                if r is not None:
                    self._obs[i] = r[0]
                    self._autoreset[i] = False
                    self._elapsed[i] = 0
                    infos = self._add_info(infos, r[1], i)
            return self.batch_obs(self._obs), infos
        res = self._run("reset", lambda ids: [(seeds[i], options) for i in ids])
        infos = self._infos([info for _, info in res])
        self._autoreset = [False] * self.num_envs
        self._elapsed = [0] * self.num_envs
        self._obs = [o for o, _ in res]
        return self.batch_obs(self._obs), infos

    def _reset_mask(self, mask):
        """``options["reset_mask"]`` as a list (:func:`.vector_options.check_reset_mask`)."""
        return check_reset_mask(mask, self.num_envs)

    def step(self, actions):
        """Step every env with its action (autoreset as ``autoreset_mode`` says).

        :param actions: a batch with one action per env.
        :returns: ``(observations, rewards, terminations, truncations, infos)``, batched.
        :raises ValueError: for an invalid action (no env moves), or an env that must be reset first (DISABLED).
        :raises RuntimeError: when a worker fails (the vector env is then unusable).
        """
        doses = self.doses(actions)  # every action validated before any env moves
        if self.autoreset_mode is not AutoresetMode.NEXT_STEP:
            return self._step_same_or_disabled(doses)
        auto = self._autoreset
        doses = [None if a else d for a, d in zip(auto, doses)]
        res = self._run("step", lambda ids: [doses[i] for i in ids])
        # plain lists until the end: numpy's per-element access costs ~0.1-0.3 us a time on the critical path
        cap = self.max_episode_steps
        elapsed = [0 if a else e + 1 for a, e in zip(auto, self._elapsed)]
        terms = [x[2] for x in res]
        truncs = [x[3] or (not a and cap is not None and e >= cap) for x, a, e in zip(res, auto, elapsed)]
        self._elapsed = elapsed
        self._autoreset = [te or tr for te, tr in zip(terms, truncs)]
        self._obs = [x[0] for x in res]
        return (self.batch_obs(self._obs), np.array([float(x[1]) for x in res]),
                np.array(terms, dtype=bool), np.array(truncs, dtype=bool), self._infos([x[4] for x in res]))

    def _step_same_or_disabled(self, doses):
        """SAME_STEP: an env that ends is reset at once (its last observation and info go to ``final_obs`` and
        ``final_info``; the reset's info is the env's info); DISABLED: no reset, and an env that ended refuses
        to step until ``reset(options={"reset_mask": ...})``.  The layout is ``SyncVectorEnv``'s."""
        same = self.autoreset_mode is AutoresetMode.SAME_STEP
        if not same and any(self._autoreset):
            ended = [i for i, a in enumerate(self._autoreset) if a]
            raise ValueError(f"env(s) {ended} ended on the last step and autoreset_mode is DISABLED; reset them first: "
                             f"reset(options={{'reset_mask': mask}}) with mask[i] True for each")
        res = self._run("step", lambda ids: [doses[i] for i in ids])
        cap = self.max_episode_steps
        elapsed = [e + 1 for e in self._elapsed]
        terms = [x[2] for x in res]
        truncs = [x[3] or (cap is not None and e >= cap) for x, e in zip(res, elapsed)]
        ended = [te or tr for te, tr in zip(terms, truncs)]
        obs = [x[0] for x in res]
        infos = [x[4] for x in res]
        if same and any(ended):
            after = self.run_each([("reset", None) if e else None for e in ended])
            for i, r in enumerate(after):
                if r is not None:
                    infos[i] = {"final_obs": obs[i], "final_info": infos[i], **r[1]}
                    obs[i] = r[0]
                    elapsed[i] = 0
            ended = [False] * self.num_envs
        self._elapsed = elapsed
        self._autoreset = ended
        self._obs = obs
        if any("final_obs" in i for i in infos):  # Gymnasium's own layout (final_obs: an object array of obs)
            out = {}
            for i, info in enumerate(infos):
                out = self._add_info(out, info, i)
        else:
            out = self._infos(infos)
        return (self.batch_obs(obs), np.array([float(x[1]) for x in res]), np.array(terms, dtype=bool),
                np.array(truncs, dtype=bool), out)

    def render(self):
        """Every env's frame.

        :returns: a tuple of RGB arrays, one per env, or None without ``render_mode="rgb_array"``.
        """
        if self.render_mode != "rgb_array":
            return None
        return tuple(self._run("render", lambda ids: None))

    # ------------------------------------- the lane pool (for sb3.py and tissue_env.evaluation)
    def run_each(self, commands):
        """One command per env, every lane at once, no autoreset: ``commands[i]``
        is ``("step", doses)`` (doses in [0, 1], e.g. from :meth:`doses`),
        ``("reset", seed)`` or None (env i idles).  Returns per env ``(obs,
        reward, terminated, truncated, info)``, ``(obs, info)`` or None.  The
        vector env's own step counters and autoreset flags are not touched:
        use it instead of :meth:`step` / :meth:`reset`, not between them.

        :param commands: one command (or None) per env.
        :returns: one result (or None) per env.
        :raises ValueError: for a list of another length or a bad seed.
        """
        if len(commands) != self.num_envs:
            raise ValueError(f"commands: {len(commands)} given; allowed: one per env ({self.num_envs})")
        for i, c in enumerate(commands):
            if c is not None and c[0] == "reset" and c[1] is not None and not _is_seed(c[1]):
                raise invalid(f'commands[{i}]: seed', c[1], 'None or an integer >= 0', width=80)
        commands = [("reset", int(c[1])) if c is not None and c[0] == "reset" and c[1] is not None else c
                    for c in commands]
        return self._run("each", lambda ids: [commands[i] for i in ids])

    def step_reset(self, doses):
        """Step every env with its doses; an env whose episode ends is reset
        at once (SB3's convention).  Per env ``(obs, reward, terminated,
        truncated, info, after)``, ``after`` = the reset's ``(obs, info)`` or None.

        :param doses: one list of doses per env (:meth:`doses`).
        :returns: one result per env.
        """
        return self._run("step_reset", lambda ids: [doses[i] for i in ids])

    def reset_each(self, seeds, options=None):
        """Reset env i with ``seeds[i]`` (and ``options[i]``).

        :param seeds: as :meth:`reset`'s ``seed``.
        :param options: None, or one options dict (or None) per env.
        :returns: per env ``(obs, info)``.
        :raises ValueError: for invalid seeds.
        """
        seeds = self._seeds(list(seeds) if isinstance(seeds, tuple) else seeds, "seeds")
        options = options or [None] * self.num_envs
        return self._run("reset", lambda ids: [(seeds[i], options[i]) for i in ids])

    def ping(self):
        """One command / reply round trip with no work through every worker lane
        (python -m studies.speed.bench_env times the channel with it)."""
        for lane in self._lanes:
            lane.submit("ping", None)
        for lane in self._lanes:
            lane.result()

    @property
    def local_env(self) -> TherapyEnv:
        """Env 0, which lives in this process (its config, spaces, codec and render mode are every env's)."""
        return self._local.envs[0]

    def close_extras(self, **kwargs):
        """Stop the worker lanes and close the envs of this process (``close()`` calls it).

        :param kwargs: unused (Gymnasium's signature).
        """
        self._stop_lanes()
        for env in getattr(self, "_local", Group([])).envs:
            env.close()

    def __del__(self):
        try:
            if getattr(self, "_lanes", None):
                self._stop_lanes()
        except Exception:  # at interpreter exit multiprocessing may be torn down; its atexit stops daemons
            pass

    # ------------------------------------------------------------ helpers
    def doses(self, actions):
        """The doses of every env as lists (they pickle ~5x faster than arrays),
        the batch checked at once by the env's codec (the same values, bit for
        bit, and the same message prefixed by the env, as a single env).

        :param actions: a batch with one action per env.
        :returns: one list of doses per env.
        :raises ValueError: for a dict, a batch of another length, or an invalid action.
        """
        if isinstance(actions, dict):
            raise ValueError("actions: a dict is invalid; allowed: a batch with one action per env")
        codec = self._local.envs[0].codec
        d = codec.doses_batch(actions)
        if len(d) != self.num_envs:
            raise ValueError(f"actions: {len(d)} given; allowed: one per env ({self.num_envs})")
        return d.tolist()

    def _infos(self, infos):
        """Gymnasium's vector info layout (key -> array over envs, "_key" -> mask),
        as ``VectorEnv._add_info`` builds it env by env (tests/test_envs.py
        checks they agree), built column-wise when every env has the same keys
        in the same order (always, from one config: every step has the same keys)."""
        first = infos[0]
        keys = tuple(first)
        if any(tuple(i) != keys for i in infos):
            out = {}
            for k, info in enumerate(infos):
                out = self._add_info(out, info, k)
            return out
        n = self.num_envs
        cols = list(zip(*[tuple(i.values()) for i in infos]))  # cols[j]: key j's value in every env
        out = dict.fromkeys(keys)  # keeps the env's key order
        groups = {}  # scalar columns by type: one numpy call per type, its rows the keys
        for j, (key, v) in enumerate(first.items()):
            t = type(v)
            if t is int or t is float or t is bool:
                groups.setdefault(t, []).append(j)
            elif t is np.ndarray:
                out[key] = _stack(cols[j])
            elif t is dict:
                out[key] = self._infos(cols[j])
            else:
                arr = np.empty(n, dtype=object)
                arr[:] = cols[j]
                out[key] = arr
        for t, js in groups.items():
            for j, row in zip(js, np.array([cols[j] for j in js], dtype=t)):
                out[keys[j]] = row
        for key, mask in zip(keys, np.ones((len(keys), n), dtype=bool)):
            out["_" + key] = mask
        return out

    @staticmethod
    def batch_obs(obs):
        """A fresh batch (every call: Gymnasium's checker asks for that).

        :param obs: one observation per env (arrays, or dicts of arrays).
        :returns: the stacked array (or dict of arrays).
        """
        if isinstance(obs[0], dict):
            return {k: _stack([o[k] for o in obs]) for k in obs[0]}
        return _stack(obs)


def make_vector(num_envs=2, preset="tissue_env/Therapy-v0", **kwargs):
    """The registered ids' vector entry point.

    :param num_envs: the number of envs.
    :param preset: the registered id or preset name.
    :param kwargs: :class:`TherapyVectorEnv`'s other options and TherapyConfig fields.
    :returns: the :class:`TherapyVectorEnv`.
    """
    return TherapyVectorEnv(num_envs=num_envs, preset=preset, **kwargs)
