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

Why processes, shared memory and polling (``scripts/bench_env.py``,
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

Same spaces, rewards and infos as :class:`TherapyEnv`; autoreset mode
NEXT_STEP (the step after an episode ends resets that env and returns reward
0, like Gymnasium's own vector envs); ``reset(seed=s)`` seeds env i with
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

import atexit
import ctypes
import multiprocessing as mp
import multiprocessing.util  # noqa: F401  its atexit handler first, so that ours (below) runs before it
import os
import pickle
import platform
import signal
import threading
import time
import traceback
import weakref
from concurrent.futures import ThreadPoolExecutor

import numpy as np
from gymnasium.vector import AutoresetMode, VectorEnv
from gymnasium.vector.utils import batch_space

from .config import TherapyConfig
from .therapy_env import TherapyEnv

SPIN = 0.005          # seconds a waiting lane polls its pipe before sleeping in the kernel
STEP_TIMEOUT = 300.0  # seconds a lane may take to answer one command (reset, step, render) before it is
                      # declared hung; ``timeout=`` changes it, ``timeout=None`` waits forever
BACKENDS = ("processes", "threads")
_PROTO = pickle.HIGHEST_PROTOCOL


def usable_cpus() -> int:
    try:
        return len(os.sched_getaffinity(0))
    except (AttributeError, OSError):
        return os.cpu_count() or 1


def _stack(arrays):
    """``np.stack`` for arrays of one shape, in ~1 us instead of ~4.6 (np.array
    of equal-shape arrays stacks them; a ragged batch raises)."""
    return np.array(list(arrays))


class _Group:
    """The envs of one lane and the commands a lane runs on them (the same
    code in the calling process, a thread or a worker process)."""

    def __init__(self, envs):
        self.envs = envs

    def run(self, cmd, arg):
        if cmd == "step":
            return [self._step(e, d) for e, d in zip(self.envs, arg)]
        if cmd == "step_reset":  # SB3's convention: an env whose episode ends is reset in the same step
            out = []
            for e, d in zip(self.envs, arg):
                r = self._step(e, d)
                out.append(r + (e.reset() if r[2] or r[3] else None,))
            return out
        if cmd == "reset":  # arg: (seed, options) per env
            return [e.reset(seed=s, options=o) for e, (s, o) in zip(self.envs, arg)]
        if cmd == "each":  # arg per env: ("step", doses), ("reset", seed) or None (leave it alone)
            return [None if a is None else self._step(e, a[1]) if a[0] == "step" else e.reset(seed=a[1])
                    for e, a in zip(self.envs, arg)]
        if cmd == "ping":  # a round trip with no work (scripts/bench_env.py times the channel with it)
            return None
        if cmd == "render":
            return [e.render() for e in self.envs]
        if cmd == "close":
            for e in self.envs:
                e.close()
            return None
        raise ValueError(f"unknown lane command {cmd!r}")

    @staticmethod
    def _step(env, doses):
        if doses is None:  # NEXT_STEP autoreset of an env whose episode ended on the previous step
            obs, info = env.reset()
            return obs, 0.0, False, False, info
        reward, term, trunc, reason, err = env.core.step(doses)
        return env._obs(), reward, term, trunc, env.core.info(reason, err)


# A lane's channel: one message in flight each way (a command, then its reply).  On x86 a message goes
# through shared memory: the sender copies it into its buffer and then bumps a counter the receiver watches
# (a round trip ~3x shorter than through a polled pipe: results/bench_env.md; x86 keeps stores in order, so
# the counter is never seen before the bytes).  Elsewhere, and for a message larger than the buffer, the pipe
# carries the bytes.
# A receiver that has checked for `spin` seconds in vain raises its "asleep" flag and blocks on the pipe;
# a sender that sees the flag rings it (an empty message).  Flag and counter are each written by one side
# and read by the other, so both sides put a full barrier between their store and their load (any locked
# instruction is one on x86: a lock's acquire), and a sleeper re-checks every _NAP seconds regardless.
_SHARED_MEMORY = platform.machine().lower() in ("x86_64", "amd64", "i386", "i686", "x86")
SHM_BYTES = 1 << 22     # per direction and lane; a larger message (e.g. many rendered frames) goes by pipe
_NAP = 0.1              # a sleeping side's longest block before it re-checks (and checks its peer is alive)


class _Channel:
    """What a lane's two ends share: the pipe, a header [sent to worker, its
    length, sent to main, its length, worker asleep, main asleep] (length
    -1: the bytes are in the pipe) and a buffer each way.  Made in the
    parent and handed to the worker at its start."""

    def __init__(self, ctx, shm=None):
        self.parent_conn, self.child_conn = ctx.Pipe()
        if _SHARED_MEMORY if shm is None else shm:
            self.header = ctx.RawArray(ctypes.c_int64, 6)
            self.buffers = (ctx.RawArray(ctypes.c_uint8, SHM_BYTES), ctx.RawArray(ctypes.c_uint8, SHM_BYTES))
        else:
            self.header = self.buffers = None


class _End:
    """One end of a lane's channel (``side`` 0: the worker's, 1: main's)."""

    def __init__(self, conn, header, buffers, side):
        self.conn = conn
        self.shm = header is not None
        self._barrier = threading.Lock()  # this end's own (a module-wide one could be inherited held by a fork)
        if self.shm:
            self.h = np.frombuffer(header, dtype=np.int64)
            self.o, self.i = (2, 0) if side == 0 else (0, 2)  # header slots: what this end sends / receives
            self.me, self.peer = 4 + side, 5 - side           # the asleep flags
            self.out_buf = np.frombuffer(buffers[1 - side], dtype=np.uint8)
            self.in_buf = np.frombuffer(buffers[side], dtype=np.uint8)
        self.sent = self.got = 0

    def send(self, data: bytes):
        if not self.shm:
            self.conn.send_bytes(data)
            return
        self.sent += 1
        n = len(data)
        if n <= len(self.out_buf):
            self.out_buf[:n] = np.frombuffer(data, dtype=np.uint8)
            self.h[self.o + 1] = n
            self.h[self.o] = self.sent  # published after the bytes
            self._full_barrier()
            if self.h[self.peer]:
                self.conn.send_bytes(b"")  # the doorbell
        else:  # announce first (the pipe blocks the sender until the receiver reads): that wakes a sleeper too
            self.h[self.o + 1] = -1
            self.h[self.o] = self.sent
            self.conn.send_bytes(data)

    def _full_barrier(self):  # a lock's acquire is a locked instruction: a full barrier on x86
        self._barrier.acquire()
        self._barrier.release()

    def ready(self):
        return self.h[self.i] != self.got if self.shm else self.conn.poll(0)

    def recv(self) -> bytes:
        if not self.shm:
            return self.conn.recv_bytes()
        n = int(self.h[self.i + 1])
        self.got += 1
        if n >= 0:
            return self.in_buf[:n].tobytes()
        while True:  # the message's bytes, after any doorbells rung before it
            data = self.conn.recv_bytes()
            if data:
                return data

    def wait(self, spin, alive):
        """Until a message is there: check for ``spin`` seconds, then sleep on
        the pipe (woken by the doorbell), calling ``alive()`` every ``_NAP``."""
        if self.ready():
            return
        end = time.perf_counter() + spin
        while time.perf_counter() < end:
            if self.ready():
                return
        if not self.shm:
            while not self.conn.poll(1.0):
                alive()
            return
        self.h[self.me] = 1
        try:
            self._full_barrier()
            while not self.ready():
                if self.conn.poll(_NAP) and not self.ready():
                    self.conn.recv_bytes()  # nothing announced, so the pipe holds a doorbell (or the peer is gone)
                alive()
        finally:
            self.h[self.me] = 0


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


def _enc_step(r):
    """(obs, reward, terminated, truncated, info[, (obs, info) after a same-step reset or None])"""
    out = (_enc_obs(r[0]), r[1], r[2], r[3], _enc_info(r[4]))
    if len(r) == 6:
        out += (None if r[5] is None else (_enc_obs(r[5][0]), _enc_info(r[5][1])),)
    return out


def _dec_step(r):
    out = (_dec_obs(r[0]), r[1], r[2], r[3], _dec_info(r[4]))
    if len(r) == 6:
        out += (None if r[5] is None else (_dec_obs(r[5][0]), _dec_info(r[5][1])),)
    return out


_ENCODED = ("step", "step_reset")  # the commands whose replies go through _enc_step / _dec_step


def _serve(channel, config, render_mode, count, spin, parent_pid):
    """A worker process: build ``count`` envs, then run commands until "close"
    or until the parent is gone."""
    signal.signal(signal.SIGINT, signal.SIG_IGN)  # Ctrl-C is the parent's to handle; it closes us
    channel.parent_conn.close()
    end = _End(channel.child_conn, channel.header, channel.buffers, side=0)

    def alive():
        if os.getppid() != parent_pid:
            raise EOFError("parent gone")

    try:
        group = _Group([TherapyEnv(config, render_mode=render_mode) for _ in range(count)])
        end.send(pickle.dumps(("ok", os.getpid()), _PROTO))
    except BaseException:
        end.send(pickle.dumps(("error", traceback.format_exc()), _PROTO))
        return
    while True:
        try:
            end.wait(spin, alive)
            cmd, arg = pickle.loads(end.recv())
        except (EOFError, OSError):
            return
        try:
            out = group.run(cmd, arg)
            if cmd in _ENCODED:
                out = [_enc_step(r) for r in out]
            out = ("ok", out)
        except BaseException:
            out = ("error", traceback.format_exc())
        end.send(pickle.dumps(out, _PROTO))
        if cmd == "close":
            return


def _proc_state(pid):
    """One letter of /proc/<pid>/stat (R running, S sleeping, T stopped, Z zombie), or '?'."""
    try:
        with open(f"/proc/{pid}/stat") as fh:
            return fh.read().rsplit(")", 1)[1].split()[0]
    except (OSError, IndexError):
        return "?"


_STATES = {"T": "stopped (SIGSTOP?)", "t": "stopped by a debugger", "Z": "a zombie", "D": "in uninterruptible I/O",
           "R": "running", "S": "sleeping"}


class _ProcessLane:
    def __init__(self, ctx, index, env_ids, config, render_mode, spin, timeout=STEP_TIMEOUT, shm=None):
        self.index, self.env_ids, self.spin, self.timeout = index, env_ids, spin, timeout
        self._cmd = None  # the command whose reply is awaited (the first reply: "ready")
        self._deadline = None
        self.hung = False
        ch = _Channel(ctx, shm)
        self.proc = ctx.Process(target=_serve, args=(ch, config, render_mode, len(env_ids), spin, os.getpid()),
                                name=f"tissue_env-lane{index}", daemon=True)
        self.proc.start()
        _LIVE_PROCS.add(self.proc)
        ch.child_conn.close()
        self.conn = ch.parent_conn
        self.end = _End(ch.parent_conn, ch.header, ch.buffers, side=1)
        self._deadline = None if timeout is None else time.monotonic() + timeout  # the "ready" reply

    def _what(self):
        return f"vector env lane {self.index} (worker pid {self.proc.pid}, envs {self.env_ids})"

    def _alive(self):
        if not self.proc.is_alive():
            raise RuntimeError(f"{self._what()} died (exit code {self.proc.exitcode})")
        if self._deadline is not None and time.monotonic() > self._deadline:
            self.hung = True
            st = _proc_state(self.proc.pid)
            raise RuntimeError(f"{self._what()} did not answer '{self._cmd or 'start'}' within the timeout of "
                               f"{self.timeout:g} s (the worker is {_STATES.get(st, st)}); the vector env is unusable: "
                               f"close() it (which kills the worker); TherapyVectorEnv(timeout=...) sets the limit")

    def submit(self, cmd, arg):
        self._cmd = cmd
        try:
            self.end.send(pickle.dumps((cmd, arg), _PROTO))
        except OSError:
            self._alive()
            raise
        self._deadline = None if self.timeout is None else time.monotonic() + self.timeout

    def result(self):
        try:
            self.end.wait(self.spin, self._alive)
            status, payload = pickle.loads(self.end.recv())
        except (EOFError, OSError):
            self.proc.join(1.0)
            raise RuntimeError(f"{self._what()} died (exit code {self.proc.exitcode})") from None
        if status == "error":
            raise RuntimeError(f"{self._what()} failed:\n{payload}")
        if self._cmd in _ENCODED:
            payload = [_dec_step(r) for r in payload]
        return payload

    def stop(self, timeout=5.0):
        """Ask the worker to exit; then SIGTERM; then SIGKILL (a stopped worker ignores all but SIGKILL)."""
        if self.proc.is_alive() and not self.hung and _proc_state(self.proc.pid) not in ("T", "t"):
            try:
                self.submit("close", None)
                deadline = time.perf_counter() + timeout
                while not self.end.ready() and self.proc.is_alive() and time.perf_counter() < deadline:
                    self.conn.poll(0.01)
                if self.end.ready():
                    self.end.recv()
            except (OSError, EOFError, RuntimeError):
                pass
            self.proc.join(timeout)
        _end_process(self.proc, timeout)
        self.conn.close()


def _end_process(proc, timeout=5.0):
    if proc.is_alive():
        proc.terminate()
        proc.join(min(timeout, 1.0))
    if proc.is_alive():
        proc.kill()
        proc.join(timeout)
    _LIVE_PROCS.discard(proc)


_LIVE_PROCS = weakref.WeakSet()  # every lane worker not yet ended


@atexit.register
def _end_leftover_workers():
    """At exit, end the workers of vector envs never closed.  Registered after multiprocessing's own handler,
    so it runs before it: that one SIGTERMs daemonic children and joins them, which hangs on a stopped one."""
    for proc in list(_LIVE_PROCS):
        try:
            _end_process(proc, 1.0)
        except Exception:  # noqa: BLE001  exiting: nothing to report to
            pass


class _ThreadLane:
    def __init__(self, index, env_ids, config, render_mode):
        self.index, self.env_ids = index, env_ids
        self.group = _Group([TherapyEnv(config, render_mode=render_mode) for _ in env_ids])
        self.pool = ThreadPoolExecutor(1, thread_name_prefix=f"tissue_env-lane{index}")
        self.future = None

    def submit(self, cmd, arg):
        self.future = self.pool.submit(self.group.run, cmd, arg)

    def result(self):
        f, self.future = self.future, None
        return f.result()

    def stop(self, timeout=5.0):
        self.group.run("close", None)
        self.pool.shutdown(wait=True)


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
    Per env as :class:`TherapyEnv`; autoreset mode NEXT_STEP (the step after
    an end resets that env and returns reward 0); ``max_episode_steps``
    truncates.  Lane pool for custom loops (no autoreset): :meth:`run_each`,
    :meth:`step_reset`, :meth:`reset_each`.

    ## Arguments
    ``TherapyVectorEnv(num_envs=2, config=None, preset=..., render_mode=None,
    max_episode_steps=None, workers=None, backend="processes", spin=SPIN,
    context=None, timeout=STEP_TIMEOUT, channel=None, **overrides)``.

    ## Version History
    - v0: processes with a shared-memory channel, threads backend, the lane pool.
    """

    metadata = {"render_modes": ["rgb_array"], "render_fps": 10, "autoreset_mode": AutoresetMode.NEXT_STEP}

    def __init__(self, num_envs=2, config: TherapyConfig | None = None, preset="tissue_env/Therapy-v0",
                 render_mode=None, max_episode_steps=None, workers=None, backend="processes", spin=SPIN,
                 context=None, timeout=STEP_TIMEOUT, channel=None, **overrides):
        from .therapy_env import make_registered

        self._lanes = []
        if isinstance(num_envs, bool) or not isinstance(num_envs, int) or num_envs < 1:
            raise ValueError(f"num_envs = {num_envs!r} is invalid; allowed: an integer >= 1")
        if workers is None:
            workers = min(num_envs, usable_cpus())
        if isinstance(workers, bool) or not isinstance(workers, int) or not 1 <= workers <= num_envs:
            raise ValueError(f"workers = {workers!r} is invalid; allowed: an integer in 1..num_envs = {num_envs}")
        if backend not in BACKENDS:
            raise ValueError(f"backend = {backend!r} is invalid; allowed: {BACKENDS}")
        if channel not in (None, "shm", "pipe"):
            raise ValueError(f"channel = {channel!r} is invalid; allowed: None (shared memory on x86, else a pipe), "
                             f"'shm' or 'pipe'")
        if channel == "shm" and not _SHARED_MEMORY:
            raise ValueError(f"channel = 'shm' needs x86 (its stores stay in order); this machine is "
                             f"{platform.machine()}: allowed: None or 'pipe'")
        if render_mode not in (None, "rgb_array"):
            raise ValueError(f"render_mode = {render_mode!r} is invalid for a vector env; allowed: None or "
                             f"'rgb_array' (render() returns one frame per env)")
        spin = float(spin)
        if not (np.isfinite(spin) and 0 <= spin <= 1):
            raise ValueError(f"spin = {spin!r} is invalid; allowed: [0, 1] seconds")
        if timeout is not None:
            if isinstance(timeout, bool) or not isinstance(timeout, (int, float)) or not (
                    np.isfinite(timeout) and timeout > 0):
                raise ValueError(f"timeout = {timeout!r} is invalid; allowed: None (no limit) or seconds in (0, inf)")
            timeout = float(timeout)
        # the first env validates the configuration here, before any worker starts
        first = (TherapyEnv(config, render_mode=render_mode, **overrides) if config is not None
                 else make_registered(preset, render_mode=render_mode, **overrides))
        if backend == "processes" and mp.current_process().daemon:
            backend = "threads"  # a daemonic process (e.g. a multiprocessing pool's) may not start children
        self.config = cfg = first.config
        self.num_envs = num_envs
        self.workers = workers
        self.backend = backend
        self.render_mode = render_mode
        self.max_episode_steps = max_episode_steps
        self.single_observation_space = first.observation_space
        self.single_action_space = first.action_space
        self.observation_space = batch_space(self.single_observation_space, num_envs)
        self.action_space = batch_space(self.single_action_space, num_envs)
        self._lane_envs = [list(range(j, num_envs, workers)) for j in range(workers)]
        self.worker_pids = []
        try:
            if backend == "processes":
                ctx = mp.get_context(context)
                for j in range(1, workers):  # start the workers first: they build their envs meanwhile
                    self._lanes.append(_ProcessLane(ctx, j, self._lane_envs[j], cfg, render_mode, spin, timeout,
                                                    shm=None if channel is None else channel == "shm"))
            else:
                for j in range(1, workers):
                    self._lanes.append(_ThreadLane(j, self._lane_envs[j], cfg, render_mode))
            self._local = _Group([first] + [TherapyEnv(cfg, render_mode=render_mode)
                                            for _ in self._lane_envs[0][1:]])
            if backend == "processes":
                self.worker_pids = [lane.result() for lane in self._lanes]
        except BaseException:
            self._stop_lanes()
            raise
        self._autoreset = [False] * num_envs  # env i's episode ended on the last step: reset it on the next
        self._elapsed = [0] * num_envs         # steps in env i's current episode
        self._broken = None

    # ------------------------------------------------------------- lanes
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
    def reset(self, *, seed=None, options=None):
        if seed is None:
            seeds = [None] * self.num_envs
        elif isinstance(seed, (int, np.integer)):
            seeds = [int(seed) + i for i in range(self.num_envs)]
        else:
            seeds = list(seed)
            if len(seeds) != self.num_envs:
                raise ValueError(f"seed: {len(seeds)} seeds for {self.num_envs} envs; allowed: one per env")
        res = self._run("reset", lambda ids: [(seeds[i], options) for i in ids])
        infos = self._infos([info for _, info in res])
        self._autoreset = [False] * self.num_envs
        self._elapsed = [0] * self.num_envs
        return self.batch_obs([o for o, _ in res]), infos

    def step(self, actions):
        doses = self.doses(actions)  # every action validated before any env moves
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
        return (self.batch_obs([x[0] for x in res]), np.array([float(x[1]) for x in res]),
                np.array(terms, dtype=bool), np.array(truncs, dtype=bool), self._infos([x[4] for x in res]))

    def render(self):
        if self.render_mode != "rgb_array":
            return None
        return tuple(self._run("render", lambda ids: None))

    # ------------------------------------- the lane pool (for sb3.py and tissue_env.bench)
    def run_each(self, commands):
        """One command per env, every lane at once, no autoreset: ``commands[i]``
        is ``("step", doses)`` (doses in [0, 1], e.g. from :meth:`doses`),
        ``("reset", seed)`` or None (env i idles).  Returns per env ``(obs,
        reward, terminated, truncated, info)``, ``(obs, info)`` or None.  The
        vector env's own step counters and autoreset flags are not touched:
        use it instead of :meth:`step` / :meth:`reset`, not between them."""
        if len(commands) != self.num_envs:
            raise ValueError(f"commands: {len(commands)} given; allowed: one per env ({self.num_envs})")
        return self._run("each", lambda ids: [commands[i] for i in ids])

    def step_reset(self, doses):
        """Step every env with its doses; an env whose episode ends is reset
        at once (SB3's convention).  Per env ``(obs, reward, terminated,
        truncated, info, after)``, ``after`` = the reset's ``(obs, info)`` or None."""
        return self._run("step_reset", lambda ids: [doses[i] for i in ids])

    def reset_each(self, seeds, options=None):
        """Reset env i with ``seeds[i]`` (and ``options[i]``); per env ``(obs, info)``."""
        options = options or [None] * self.num_envs
        return self._run("reset", lambda ids: [(seeds[i], options[i]) for i in ids])

    def ping(self):
        """One command / reply round trip with no work through every worker lane
        (scripts/bench_env.py times the channel with it)."""
        for lane in self._lanes:
            lane.submit("ping", None)
        for lane in self._lanes:
            lane.result()

    @property
    def local_env(self) -> TherapyEnv:
        """Env 0, which lives in this process (its config, spaces, codec and render mode are every env's)."""
        return self._local.envs[0]

    def close_extras(self, **kwargs):
        self._stop_lanes()
        for env in getattr(self, "_local", _Group([])).envs:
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
        bit, and the same message prefixed by the env, as a single env)."""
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
        in the same order (the usual case: only a last step adds "end")."""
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
        """A fresh batch (every call: Gymnasium's checker asks for that)."""
        if isinstance(obs[0], dict):
            return {k: _stack([o[k] for o in obs]) for k in obs[0]}
        return _stack(obs)


def make_vector(num_envs=2, preset="tissue_env/Therapy-v0", **kwargs):
    """The registered ids' vector entry point."""
    return TherapyVectorEnv(num_envs=num_envs, preset=preset, **kwargs)
