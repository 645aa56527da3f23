"""Driving a node's EventsExecutor in our own loop (rclpy 7.1: the EventsExecutor ignores
SIGINT/SIGTERM inside ``spin()``, so we call ``spin_once`` and check the context ourselves)."""
from __future__ import annotations

from typing import Callable

import rclpy


def spin_events(node, keep_going: Callable[[], bool] = lambda: True, period: float = 0.1) -> None:
    """Spin until the context shuts down (SIGINT/SIGTERM) or ``keep_going()`` is False. A shutdown
    that lands while a callback runs makes that callback fail (its publisher's context is gone):
    that ends the loop like any shutdown instead of escaping as an error."""
    from rclpy.experimental import EventsExecutor

    ex = EventsExecutor(context=node.context)
    ex.add_node(node)
    try:
        while rclpy.ok(context=node.context) and keep_going():
            try:
                ex.spin_once(timeout_sec=period)
            except Exception:
                if rclpy.ok(context=node.context):
                    raise
                break
    finally:
        ex.shutdown()
