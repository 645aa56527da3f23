"""Reading ahead: a block generator run in a background thread, so that reading the next blocks
(file I/O, decompression, CRC, sorting: numpy, zstd and zlib work that releases the GIL) overlaps
with what the caller does with the current one.

The caller sees exactly what the generator yields, in the same order, with the generator's
``on_chunk`` callbacks delivered in the caller's thread just before the block they preceded:
the same calls, in the same order, as without reading ahead. An exception raised while reading
is raised in the caller's thread at the place of the block it stopped; a caller that stops
early (break, an exception of its own) stops the reader within one block. Memory: at most
``depth`` blocks (and the raw chunks read with them) wait in the queue.
"""
from __future__ import annotations

import queue
import threading
from typing import Callable, Iterator

__all__ = ["read_ahead"]

_BLOCK, _END, _ERROR = 0, 1, 2


def read_ahead(produce: Callable[[Callable | None], Iterator], depth: int = 2,
               on_chunk: Callable | None = None, name: str = "apo_ros-read-ahead") -> Iterator:
    """Iterate ``produce(callback)`` in a background thread, ``depth`` items ahead.

    Parameters
    ----------
    produce : callable(on_chunk) -> iterator
        Makes the generator; it is given a callback to call where it would call ``on_chunk``
        (None when ``on_chunk`` is None).
    depth : int
        Items read ahead at most (>= 1).
    on_chunk : callable, optional
        Called in the caller's thread with what the generator passed to its callback, in order,
        before the item that followed it.

    Yields
    ------
    What ``produce`` yields.
    """
    q: queue.Queue = queue.Queue(maxsize=max(1, int(depth)))
    stop = threading.Event()

    def put(item) -> bool:
        while not stop.is_set():
            try:
                q.put(item, timeout=0.1)
                return True
            except queue.Full:
                continue
        return False

    def work() -> None:
        pending: list = []
        gen = None
        try:
            gen = produce(pending.append if on_chunk is not None else None)
            for item in gen:
                raws, pending[:] = list(pending), []
                if not put((_BLOCK, raws, item)):
                    return
            put((_END, list(pending), None))
        except BaseException as exc:  # raised in the caller's thread, where it belongs
            put((_ERROR, list(pending), exc))
        finally:
            if gen is not None and hasattr(gen, "close"):
                gen.close()

    thread = threading.Thread(target=work, name=name, daemon=True)
    thread.start()
    try:
        while True:
            kind, raws, item = q.get()
            for raw in raws:
                on_chunk(raw)
            if kind == _END:
                return
            if kind == _ERROR:
                raise item
            yield item
    finally:
        stop.set()
        while thread.is_alive():  # unblock a put, then wait for the generator's own clean-up
            try:
                q.get(timeout=0.05)
            except queue.Empty:
                pass
        thread.join()
