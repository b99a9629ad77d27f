"""Evaluation over forked worker processes: each inherits the env and the agent (unpickled, so a lambda will
do), runs the chunks of seeds the parent hands out, and reports every episode's start and record; a worker
that fails or dies ends the evaluation with :class:`~tissue_env.evaluation.EvaluationError` naming the seed,
and every worker ends with the evaluating process (even a SIGKILLed one)."""
from __future__ import annotations

import multiprocessing as mp
import os

from .episodes import EvaluationError, _agent, _describe, _episode, _failed, _job_name, _keep, _make_env, _play

_JOB = None  # (env, factory) of the evaluation in flight: forked workers inherit it unpickled
STOP_GRACE = 2.0   # seconds a stopped worker gets to exit after SIGTERM before SIGKILL


def _die_with_parent(parent_pid):
    """In a forked worker: exit when the evaluating process is gone, leave Ctrl-C to the parent
    (:func:`tissue_env._workers.die_with_parent`)."""
    from .._workers import die_with_parent

    die_with_parent(parent_pid)


def _child(conn, parent_pid):
    """A forked worker: run the chunks of (index, seed or (seed, replicate)) the parent sends, reporting each
    episode's start and record; an exception (any: KeyboardInterrupt and SystemExit too) is reported and ends
    the worker."""
    from . import run_episode  # looked up on the package: what a caller patches there reaches the workers

    _die_with_parent(parent_pid)
    env, factory = _JOB
    i = None
    try:
        agent = _agent(factory, env.config)
        while True:
            work = conn.recv()
            if work is None:
                break
            for i, job in work:
                conn.send(("start", i))
                rec = _play(run_episode, env, agent, job)
                conn.send(("done", i, rec))
            i = None
            conn.send(("idle",))
    except BaseException as e:   # reported to the parent, which raises EvaluationError naming the seed
        try:
            conn.send(("error", i, _describe(e)))
        except BaseException:
            pass
        os._exit(1)
    os._exit(0)


def _stop(procs):
    """End every worker still alive: SIGTERM, then SIGKILL after STOP_GRACE (a stopped one, too); reap all."""
    import time

    for p in procs:
        if p.is_alive():
            p.terminate()
    end = time.monotonic() + STOP_GRACE
    for p in procs:
        p.join(max(0.0, end - time.monotonic()))
    for p in procs:
        if p.is_alive():
            p.kill()
            p.join(5.0)


def _exit_text(code):
    """How a worker ended, from its exit code (a signal by name)."""
    import signal

    if code is None:
        return "ended"
    if code < 0:
        try:
            name = signal.Signals(-code).name
        except ValueError:
            name = f"signal {-code}"
        return f"was killed by {name}" + (" (as the OOM killer does)" if name == "SIGKILL" else "")
    return f"exited with status {code}"


def _evaluate_forked(task, overrides, factory, seeds, workers, chunk):
    """:func:`~tissue_env.evaluation.evaluate` over ``workers`` forked processes, ``chunk`` seeds handed out at
    a time."""
    global _JOB
    env = _make_env(task, overrides)   # a bad configuration is refused here, before any worker starts
    pool = _Pool(seeds, chunk)
    _JOB = (env, factory)
    try:
        pool.start(workers)
        pool.serve()
    except EvaluationError:
        _stop(pool.procs)
        raise
    except BaseException as e:   # Ctrl-C in this process: stop the workers, keep what finished
        _stop(pool.procs)
        _keep(e, seeds, pool.out)
        raise
    finally:
        _JOB = None
        for c in pool.conns:
            c.close()
    _stop(pool.procs)
    return pool.out


class _Pool:
    """The forked workers of one evaluation: their processes and pipes, the seed index each is running (None
    between episodes), which are still serving, the chunks of (index, seed) left, and the records by index."""

    def __init__(self, seeds, chunk):
        self.seeds = seeds
        self.out = [None] * len(seeds)
        self.todo = [list(enumerate(seeds))[k: k + chunk] for k in range(0, len(seeds), chunk)]
        self.todo.reverse()
        self.procs, self.conns, self.running, self.alive = [], [], [], []

    def start(self, workers):
        """Fork up to ``workers`` workers (one per chunk at most) and hand each its first chunk."""
        ctx = mp.get_context("fork")
        for _ in range(min(workers, len(self.todo))):
            a, b = ctx.Pipe()
            p = ctx.Process(target=_child, args=(b, os.getpid()), daemon=True)
            p.start()
            b.close()
            self.procs.append(p)
            self.conns.append(a)
            self.running.append(None)
            self.alive.append(True)
        for c in self.conns:
            c.send(self.todo.pop())

    def serve(self):
        """Answer the workers until every one has been told to stop; a worker gone without a word (killed, or
        ``os._exit``) raises :class:`~tissue_env.evaluation.EvaluationError`."""
        from multiprocessing.connection import wait

        procs, conns, alive = self.procs, self.conns, self.alive
        while any(alive):
            ready = wait([c for c, a in zip(conns, alive) if a] + [p.sentinel for p, a in zip(procs, alive) if a])
            for w in range(len(procs)):
                if not alive[w]:
                    continue
                c = conns[w]
                if c in ready or procs[w].sentinel in ready:
                    try:
                        while alive[w] and c.poll():
                            self.handle(w, c.recv())
                    except (EOFError, OSError):
                        pass
                    if alive[w] and procs[w].sentinel in ready:   # gone without a word: killed, or os._exit
                        procs[w].join(1.0)
                        raise self.fail(w, f"the worker {_exit_text(procs[w].exitcode)}")

    def fail(self, w, what):
        """The :class:`~tissue_env.evaluation.EvaluationError` of worker ``w``, naming the seed it was running."""
        i = self.running[w]
        job = self.seeds[i] if i is not None else None
        where = f"the episode of {_job_name(job)}" if job is not None else "a worker between episodes"
        return _failed(f"{where} failed in worker pid {self.procs[w].pid}: {what}", self.seeds, self.out,
                       seed=_episode(job)[0] if job is not None else None)

    def handle(self, w, msg):
        """One message of worker ``w``: an episode's start or record, its error, or that it is idle (it gets the
        next chunk, or is told to stop)."""
        kind = msg[0]
        if kind == "start":
            self.running[w] = msg[1]
        elif kind == "done":
            self.out[msg[1]] = msg[2]
            self.running[w] = None
        elif kind == "error":
            self.running[w] = msg[1]
            raise self.fail(w, msg[2])
        elif self.todo:   # idle
            self.conns[w].send(self.todo.pop())
        else:
            self.conns[w].send(None)
            self.alive[w] = False
