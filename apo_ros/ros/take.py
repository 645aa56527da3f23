"""Draining raw subscriptions together with their message info, without an executor.

The recorder, the latency benchmark and a sources file's subscriptions (``Receiver``) need, for
every message, the middleware's source and receive timestamps. The EventsExecutor cannot hand message info to a callback (a two-argument
callback fails inside it) and the SingleThreadedExecutor is too slow at 8 topics x 1 kHz; so we
wait on a wait set of the subscriptions and drain each ready one with ``take_message`` - the
calls rclpy's own executors make (rclpy 7.1, pinned). Measured: 8000 messages/s, none lost.
"""
from __future__ import annotations

from typing import Iterator

from rclpy.impl.implementation_singleton import rclpy_implementation as _rclpy
from rclpy.type_support import check_is_valid_msg_type


def drain(node, subscriptions: list, timeout_ns: int) -> Iterator[tuple[object, bytes, dict]]:
    """Wait up to ``timeout_ns`` for any of ``subscriptions`` (created with raw=True), then yield
    (subscription, cdr_bytes, info) for every message ready; info has 'source_timestamp' and
    'received_timestamp' (ns)."""
    if not subscriptions:
        return
    ws = _rclpy.WaitSet(len(subscriptions), 0, 0, 0, 0, 0, node.context.handle)
    for s in subscriptions:
        ws.add_subscription(s.handle)
    ws.wait(timeout_ns)
    ready = ws.get_ready_entities("subscription")
    for s in subscriptions:
        if s.handle.pointer not in ready:
            continue
        while True:
            with s.handle:
                got = s.handle.take_message(s.msg_type, True)
            if got is None:
                break
            yield s, got[0], got[1]


class Receiver:
    """Subscriptions a thread of their own drains, each message handed on with the middleware's
    receive timestamp: what times a message without a header (a sources file's headerless
    topics) where it arrived, not when a busy executor got round to it.

    The subscriptions are made on ``node`` but not registered with it, so that no executor takes
    their messages; ``handle(topic, data, received_ns)`` is called in the thread, under ``lock``
    (what the node's other callbacks hold when they touch the same state). ``close()`` stops
    the thread and destroys the subscriptions.
    """

    max_batch = 256  # messages taken per topic and wake-up: a flooding topic cannot starve the others

    def __init__(self, node, topics: dict[str, type], qos, handle, lock, poll_s: float = 0.1):
        import threading

        self._context = node.context
        self._subs = []
        try:
            for topic, cls in topics.items():
                check_is_valid_msg_type(cls)  # imports its type support, as create_subscription does
                with node.handle:
                    h = _rclpy.Subscription(node.handle, cls, topic, qos.get_c_qos_profile())
                self._subs.append(_Raw(topic, cls, h))
        except Exception:
            self.close()
            raise
        self._handle, self._lock, self._poll_ns = handle, lock, int(poll_s * 1e9)
        self._stop = threading.Event()
        self.error = ""  # what ended the thread, when something did
        self._thread = threading.Thread(target=self._run, name="apo-sources", daemon=True)
        self._thread.start()

    @property
    def topics(self) -> list[str]:
        return [s.topic for s in self._subs]

    def _run(self) -> None:
        try:
            ws = _rclpy.WaitSet(len(self._subs), 0, 0, 0, 0, 0, self._context.handle)
            while not self._stop.is_set() and self._context.ok():
                ws.clear_entities()
                for s in self._subs:
                    ws.add_subscription(s.handle)
                ws.wait(self._poll_ns)
                ready = ws.get_ready_entities("subscription")
                batch = []
                for s in self._subs:
                    if s.handle.pointer not in ready:
                        continue
                    for _ in range(self.max_batch):
                        with s.handle:
                            got = s.handle.take_message(s.msg_type, True)
                        if got is None:
                            break
                        batch.append((got[1]["received_timestamp"], s.topic, got[0]))
                # in the order they arrived, whatever topic: the sample rule sees what a bag's log shows
                batch.sort(key=lambda b: b[0])
                with self._lock:
                    for received, topic, data in batch:
                        if self._stop.is_set():
                            break
                        self._handle(topic, data, received)
        except Exception as exc:  # the context shut down under the wait; anything else is said
            if not self._stop.is_set() and self._context.ok():
                self.error = f"{type(exc).__name__}: {exc}"

    def close(self, timeout: float = 2.0) -> None:
        if hasattr(self, "_stop"):
            self._stop.set()
            if self._thread.is_alive():
                self._thread.join(timeout)
        for s in self._subs:
            try:
                s.handle.destroy_when_not_in_use()
            except Exception:
                pass
        self._subs = []


class _Raw:
    """A subscription handle as ``drain`` and Receiver use it."""

    __slots__ = ("topic", "msg_type", "handle")

    def __init__(self, topic: str, msg_type: type, handle):
        self.topic, self.msg_type, self.handle = topic, msg_type, handle
