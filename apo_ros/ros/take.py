"""Draining raw subscriptions together with their message info, without an executor.

The recorder (and the latency benchmark) need, for every message, the middleware's source and
receive timestamps. The EventsExecutor cannot hand message info to a callback (a two-argument
callback fails inside it) and the SingleThreadedExecutor is too slow at 8 topics x 1 kHz; so we
wait on a wait set of the subscriptions and drain each ready one with ``take_message`` - the
calls rclpy's own executors make (rclpy 7.1, pinned). Measured: 8000 messages/s, none lost.
"""
from __future__ import annotations

from typing import Iterator

from rclpy.impl.implementation_singleton import rclpy_implementation as _rclpy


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
