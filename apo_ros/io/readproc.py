"""Reading in a process of its own: ``read_ahead`` (io/readahead.py) with the generator run in a
child process, so that reading and decoding (much of it Python work that holds the GIL) runs
beside the caller on another core instead of taking turns with it for one interpreter lock.
The child is a plain ``python -c`` started with subprocess and told what to run over a socket:
it never imports the caller's main module (a script needs no ``if __name__ == "__main__"``).

The caller sees exactly what the generator yields, in the same order, with its ``on_chunk``
callbacks delivered in the caller's thread just before the block they preceded, and the
generator's return value as ``finish`` (the reading's findings: damage, messages lost, ...). An
exception raised while reading is raised in the caller at the place of the block it stopped (a
project error as itself, with its own ``where``; anything else as a ``BagError`` naming what
is read, with its text; so is a reading process that cannot start); a
child that dies without a word (killed, out of memory) is a ``BagError`` naming its exit code,
never a hang. A caller that stops early stops the child: asked first (its socket closed), then
terminated and killed after timeouts; a caller that dies takes the child with it (its next
send or wait fails).

Transport: items are pickled (protocol 5, arrays out of band) into one of ``depth`` slots of an
anonymous shared memory file (``memfd_create``: nothing in /dev/shm to leak if either process
is killed) and copied out by the caller when it takes them, the slot handed back at once
(measured here, 1.3 GB in 7 MB items under load: 4.2 GB/s, against 0.23 GB/s through a default
pipe); an item bigger than a slot goes through the socket. Memory: at most ``depth`` items
wait, plus the slots themselves.

``read_in_process`` is used where it pays: one long bag (a fleet's bags already keep every core
busy, one per bag); ``can_read_in_process`` says whether this system can (Linux memfd).
"""
from __future__ import annotations

import mmap
import multiprocessing as mp
import os
import pickle
import signal
import struct
import subprocess
import sys
import weakref
from typing import Any, Callable, Iterator

from ..errors import ApoError, BagError

__all__ = ["ReadResult", "can_read_in_process", "read_in_process"]

SLOT_BYTES = 24 << 20  # a block of 100 000 messages with its chunks to copy: about 7 MB
STOP_TIMEOUT = 5.0  # s a child is given to stop when asked, then terminated (and killed)
_HEAD = struct.Struct("<qq")  # pickle stream length, number of out-of-band buffers
_SLOT, _INLINE, _END, _ERROR = 0, 1, 2, 3


class ReadResult:
    """Filled in when the iteration ends: ``finish``, what the generator returned;
    ``peak_rss_mb``, the reading process's peak resident memory [MB] (None when read in a
    thread)."""

    def __init__(self) -> None:
        self.finish: Any = None
        self.peak_rss_mb: float | None = None


def can_read_in_process() -> bool:
    """Whether this system can read in a process of its own (Linux: memfd_create)."""
    return hasattr(os, "memfd_create")


def _dumps(obj) -> tuple[bytes, list]:
    bufs: list = []
    stream = pickle.dumps(obj, protocol=5, buffer_callback=bufs.append)
    return stream, [b.raw() for b in bufs]


_BOOT = ("import signal; signal.signal(signal.SIGINT, signal.SIG_IGN); "  # Ctrl-C is the caller's, from the start
         "import sys; from multiprocessing.connection import Connection; conn = Connection(int(sys.argv[1])); "
         "sys.path[:] = conn.recv(); from apo_ros.io.readproc import _child; _child(conn, int(sys.argv[2]))")


def _child(conn, fd: int) -> None:
    """The reading process: told what to run, it runs it and sends what it yields (``_BOOT``)."""
    signal.signal(signal.SIGINT, signal.SIG_IGN)  # Ctrl-C is the caller's to handle
    try:
        target, args, depth, slot_bytes, where = conn.recv()
    except EOFError:
        return
    except Exception as exc:  # noqa: BLE001 - e.g. a target that does not import here: said, not a traceback
        try:
            conn.send((_INLINE, _ERROR, 0))
            conn.send_bytes(pickle.dumps(([], BagError(f"the reading process could not start ({type(exc).__name__}: "
                                                       f"{exc})")), protocol=5))
        except (OSError, EOFError):
            pass
        return
    mem = mmap.mmap(fd, depth * slot_bytes)
    os.close(fd)
    pending: list = []
    slots = list(range(depth))

    def send(kind: int, obj) -> None:
        stream, bufs = _dumps(obj)
        size = _HEAD.size + len(stream) + sum(b.nbytes for b in bufs) + 8 * len(bufs)
        if size > slot_bytes:  # too big for a slot: through the socket
            conn.send((_INLINE, kind, len(bufs)))
            conn.send_bytes(stream)
            for b in bufs:
                conn.send_bytes(b)
            return
        while not slots:  # wait for the caller to free one (it closes the socket to stop us: EOFError)
            slots.append(conn.recv())
        s = slots.pop()
        at = s * slot_bytes
        mem[at:at + _HEAD.size] = _HEAD.pack(len(stream), len(bufs))
        at += _HEAD.size
        mem[at:at + 8 * len(bufs)] = struct.pack(f"<{len(bufs)}q", *(b.nbytes for b in bufs))
        at += 8 * len(bufs)
        mem[at:at + len(stream)] = stream
        at += len(stream)
        for b in bufs:
            mem[at:at + b.nbytes] = b
            at += b.nbytes
        conn.send((_SLOT, kind, s))

    gen = None
    try:
        gen = target(*args, pending.append)
        while True:
            try:
                item = next(gen)
            except StopIteration as stop:
                send(_END, (list(pending), stop.value, _peak_rss_mb()))
                break
            raws, pending[:] = list(pending), []
            send(_SLOT, (raws, item))
    except (EOFError, BrokenPipeError, ConnectionResetError):
        pass  # the caller has gone
    except BaseException as exc:  # noqa: BLE001 - told to the caller, who raises it where it belongs
        if not isinstance(exc, ApoError):
            exc = BagError(f"reading failed ({type(exc).__name__}: {exc})", where)
        try:
            send(_ERROR, (list(pending), exc))
        except (OSError, EOFError):
            pass
        except Exception:  # noqa: BLE001 - the chunks with it did not pickle: the error alone, as text
            try:
                send(_ERROR, ([], BagError(str(exc), getattr(exc, "where", where))))
            except (OSError, EOFError):
                pass
    finally:
        if gen is not None:
            gen.close()
        mem.close()


def _peak_rss_mb() -> float:
    """This process's peak resident memory [MB] since it started its program: VmHWM (getrusage's
    maxrss would count the caller's memory, copied at fork, before exec)."""
    try:
        with open("/proc/self/status") as fh:
            for line in fh:
                if line.startswith("VmHWM:"):
                    return int(line.split()[1]) / 1024
    except (OSError, ValueError, IndexError):
        pass
    import resource

    return resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024


def read_in_process(target: Callable[..., Iterator], args: tuple, depth: int = 2,
                    on_chunk: Callable | None = None, result: ReadResult | None = None,
                    slot_bytes: int = SLOT_BYTES, where: str = "") -> Iterator:
    """Iterate ``target(*args, callback)`` run in a spawned child process, ``depth`` items ahead.

    Parameters
    ----------
    target : callable(*args, on_chunk) -> generator
        A module-level function (it is imported by name in the child), given a callback to call
        where it would call ``on_chunk``. What it yields, passes to the callback and returns
        must pickle.
    args : tuple
        Its arguments (picklable).
    depth : int
        Items read ahead at most (>= 1), each in its own slot of ``slot_bytes``.
    on_chunk : callable, optional
        Called in the caller's thread with what the generator passed to its callback, in order,
        before the item that followed it.
    result : ReadResult, optional
        Filled in at the end: the generator's return value and the child's peak memory.
    slot_bytes : int
        Size of each shared-memory slot (bigger items go through the socket).
    where : str
        What is being read (a file, a bag folder): named by the errors raised here.

    Returns
    -------
    iterator
        What ``target`` yields. The child starts at once (it imports and starts reading while
        the caller prepares); closing the iterator, or dropping it unstarted, stops it.
    """
    depth = max(1, int(depth))
    fd = ours = theirs = mem = proc = None
    try:
        fd = os.memfd_create("apo_ros-read", os.MFD_CLOEXEC)
        os.ftruncate(fd, depth * slot_bytes)
        mem = mmap.mmap(fd, depth * slot_bytes)
        ours, theirs = mp.Pipe(duplex=True)
        proc = subprocess.Popen([sys.executable, "-c", _BOOT, str(theirs.fileno()), str(fd)],
                                pass_fds=(theirs.fileno(), fd), stdin=subprocess.DEVNULL, stdout=subprocess.DEVNULL)
        theirs.close()
        ours.send(list(sys.path))
        ours.send((target, args, depth, slot_bytes, where))
    except BaseException as exc:
        if proc is not None:
            _stop(proc, ours)
        for thing in (ours, theirs, mem):
            if thing is not None:
                thing.close()
        if isinstance(exc, (OSError, pickle.PicklingError, TypeError, AttributeError)):
            raise BagError(f"cannot start a reading process ({type(exc).__name__}: {exc})", where) from None
        raise
    finally:
        if fd is not None:
            os.close(fd)
    return _Reading(_receive(proc, ours, mem, depth, slot_bytes, on_chunk, result, where), proc, ours)


class _Reading:
    """``read_in_process``'s iterator (``pid``: the reading process's): ``close()`` stops the
    child whether or not iteration has begun (so does dropping it: a generator never started
    never runs its ``finally``)."""

    def __init__(self, items, proc, ours):
        self._items = items
        self.pid = proc.pid  # the reading process's
        self._stop = weakref.finalize(self, _stop, proc, ours)

    def __iter__(self):
        return self

    def __next__(self):
        return next(self._items)

    def close(self) -> None:
        self._items.close()
        self._stop()


def _receive(proc, ours, mem, depth, slot_bytes, on_chunk, result, where):
    mv = memoryview(mem)
    try:
        while True:
            try:
                kind, stream, bufs = _message(ours, mv, slot_bytes)
            except (EOFError, ConnectionResetError):
                code = _wait(proc)
                raise BagError(f"the reading process ended without a word (exit code {code})", where) from None
            payload = pickle.loads(stream, buffers=bufs)
            if on_chunk is not None:
                for raw in payload[0]:
                    on_chunk(raw)
            if kind == _END:
                if result is not None:
                    result.finish, result.peak_rss_mb = payload[1], payload[2]
                return
            if kind == _ERROR:
                raise payload[1]
            yield payload[1]
    finally:
        _stop(proc, ours)
        mv.release()
        mem.close()


def _message(ours, mv, slot_bytes: int) -> tuple[int, bytes, list]:
    """The next message from the child: (kind, pickle stream, out-of-band buffers), copied
    out of its slot (writable), the slot handed back at once."""
    head = ours.recv()
    if head[0] == _INLINE:
        _, kind, nbufs = head
        stream = ours.recv_bytes()
        return kind, stream, [bytearray(ours.recv_bytes()) for _ in range(nbufs)]
    _, kind, s = head
    at = s * slot_bytes
    slen, nbufs = _HEAD.unpack_from(mv, at)
    at += _HEAD.size
    lens = struct.unpack_from(f"<{nbufs}q", mv, at)
    at += 8 * nbufs
    stream = bytes(mv[at:at + slen])
    at += slen
    bufs = []
    for n in lens:
        bufs.append(bytearray(mv[at:at + n]))
        at += n
    try:
        ours.send(s)
    except OSError:  # the child has stopped (what it said before is still to be read)
        pass
    return kind, stream, bufs


def _stop(proc, ours) -> None:
    ours.close()  # the child's next wait or send ends: it stops
    _wait(proc)


def _wait(proc) -> int:
    """The child's exit code, once it has stopped: given STOP_TIMEOUT, then terminated, then killed."""
    for stop in (None, proc.terminate, proc.kill):
        if stop is not None:
            stop()
        try:
            return proc.wait(STOP_TIMEOUT)
        except subprocess.TimeoutExpired:
            continue
    return proc.wait()
