"""A lane's channel between the calling process and one worker process:
one message in flight each way, through shared memory on x86 (a pipe
elsewhere, and for a message larger than the buffer), with polling then
sleeping on the pipe.  Used by :mod:`.lanes`; measured in results/bench_env.md.
"""
from __future__ import annotations

import ctypes
import platform
import threading
import time

import numpy as np

# A lane's channel: one message in flight each way (a command, then its reply).  On x86 a message goes
# through shared memory: the sender copies it into its buffer and then bumps a counter the receiver watches
# (a round trip ~3x shorter than through a polled pipe: results/bench_env.md; x86 keeps stores in order, so
# the counter is never seen before the bytes).  Elsewhere, and for a message larger than the buffer, the pipe
# carries the bytes.
# A receiver that has checked for `spin` seconds in vain raises its "asleep" flag and blocks on the pipe;
# a sender that sees the flag rings it (an empty message).  Flag and counter are each written by one side
# and read by the other, so both sides put a full barrier between their store and their load (any locked
# instruction is one on x86: a lock's acquire), and a sleeper re-checks every NAP seconds regardless.
SHARED_MEMORY = platform.machine().lower() in ("x86_64", "amd64", "i386", "i686", "x86")
SHM_BYTES = 1 << 22     # per direction and lane; a larger message (e.g. many rendered frames) goes by pipe
NAP = 0.1              # a sleeping side's longest block before it re-checks (and checks its peer is alive)


class Channel:
    """What a lane's two ends share: the pipe, a header [sent to worker, its
    length, sent to main, its length, worker asleep, main asleep] (length
    -1: the bytes are in the pipe) and a buffer each way.  Made in the
    parent and handed to the worker at its start."""

    def __init__(self, ctx, shm=None):
        self.parent_conn, self.child_conn = ctx.Pipe()
        if SHARED_MEMORY if shm is None else shm:
            self.header = ctx.RawArray(ctypes.c_int64, 6)
            self.buffers = (ctx.RawArray(ctypes.c_uint8, SHM_BYTES), ctx.RawArray(ctypes.c_uint8, SHM_BYTES))
        else:
            self.header = self.buffers = None


class End:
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
        the pipe (woken by the doorbell), calling ``alive()`` every ``NAP``."""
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
                if self.conn.poll(NAP) and not self.ready():
                    self.conn.recv_bytes()  # nothing announced, so the pipe holds a doorbell (or the peer is gone)
                alive()
        finally:
            self.h[self.me] = 0
