"""The lanes of :class:`~.vector_env.TherapyVectorEnv`: a group of envs and
the commands run on them (:class:`Group`), the same group in a worker process
(:class:`ProcessLane`, talking through :mod:`.transport`, its messages encoded
by :mod:`.messages`) or in a thread (:class:`ThreadLane`), and how a worker is
started, watched (dead, hung, stopped) and ended, at close or at exit.
"""
from __future__ import annotations

import atexit
import multiprocessing.util  # noqa: F401  its atexit handler first, so that ours (below) runs before it
import os
import pickle
import signal
import time
import traceback
import weakref
from concurrent.futures import ThreadPoolExecutor

from .messages import ENCODED, decode_step, encode_step
from .therapy_env import TherapyEnv
from .transport import Channel, End

SPIN = 0.005          # seconds a waiting lane polls its pipe before sleeping in the kernel
STEP_TIMEOUT = 300.0  # seconds a lane may take to answer one command (reset, step, render) before it is
                      # declared hung; ``timeout=`` changes it, ``timeout=None`` waits forever
PROTO = pickle.HIGHEST_PROTOCOL


def usable_cpus() -> int:
    try:
        return len(os.sched_getaffinity(0))
    except (AttributeError, OSError):
        return os.cpu_count() or 1


class Group:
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
        if cmd == "ping":  # a round trip with no work (python -m studies.speed.bench_env times the channel with it)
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
        return env.step_doses(doses)


def serve(channel, config, render_mode, count, spin, parent_pid):
    """A worker process: build ``count`` envs, then run commands until "close"
    or until the parent is gone."""
    signal.signal(signal.SIGINT, signal.SIG_IGN)  # Ctrl-C is the parent's to handle; it closes us
    channel.parent_conn.close()
    end = End(channel.child_conn, channel.header, channel.buffers, side=0)

    def alive():
        if os.getppid() != parent_pid:
            raise EOFError("parent gone")

    try:
        group = Group([TherapyEnv(config, render_mode=render_mode) for _ in range(count)])
        end.send(pickle.dumps(("ok", os.getpid()), PROTO))
    except BaseException:
        end.send(pickle.dumps(("error", traceback.format_exc()), PROTO))
        return
    while True:
        try:
            end.wait(spin, alive)
            cmd, arg = pickle.loads(end.recv())
        except (EOFError, OSError):
            return
        try:
            out = group.run(cmd, arg)
            if cmd in ENCODED:
                out = [encode_step(r) for r in out]
            out = ("ok", out)
        except BaseException:
            out = ("error", traceback.format_exc())
        end.send(pickle.dumps(out, PROTO))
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


class ProcessLane:
    def __init__(self, ctx, index, env_ids, config, render_mode, spin, timeout=STEP_TIMEOUT, shm=None):
        self.index, self.env_ids, self.spin, self.timeout = index, env_ids, spin, timeout
        self._cmd = None  # the command whose reply is awaited (the first reply: "ready")
        self._deadline = None
        self.hung = False
        ch = Channel(ctx, shm)
        self.proc = ctx.Process(target=serve, args=(ch, config, render_mode, len(env_ids), spin, os.getpid()),
                                name=f"tissue_env-lane{index}", daemon=True)
        self.proc.start()
        _LIVE_PROCS.add(self.proc)
        ch.child_conn.close()
        self.conn = ch.parent_conn
        self.end = End(ch.parent_conn, ch.header, ch.buffers, side=1)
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
            self.end.send(pickle.dumps((cmd, arg), PROTO))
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
        if self._cmd in ENCODED:
            payload = [decode_step(r) for r in payload]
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


class ThreadLane:
    def __init__(self, index, env_ids, config, render_mode):
        self.index, self.env_ids = index, env_ids
        self.group = Group([TherapyEnv(config, render_mode=render_mode) for _ in env_ids])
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
