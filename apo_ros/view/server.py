"""A Foxglove WebSocket server for ROS 2 messages (no ROS needed): each topic becomes a channel
with message encoding ``cdr`` and the type's ``ros2msg`` schema (the text rosbag2 stores:
apo_ros.io.bag.message_definition), and every message goes out as the exact CDR bytes it came
in as, the way foxglove_bridge serves topics. The server is the Foxglove SDK's (``foxglove-sdk``):
protocol ``foxglove.sdk.v1``, per-client send queues, playback control for bags.

Loopback only: the host must be a loopback address (127.0.0.1 by default). What clients do is
counted, never fatal: subscriptions, clients that come and go (a client that disconnects, or
drops everything it subscribed to, has left), the most at once.
"""
from __future__ import annotations

import ipaddress
import sys
import threading
from typing import Callable

import foxglove
from foxglove import Channel, Context, Schema
from foxglove.websocket import Capability, ServerListener

from ..errors import ApoError, ParameterError
from ..io.bag import message_definition

DEFAULT_HOST = "127.0.0.1"
DEFAULT_PORT = 8765
# Per client, the messages the server may queue before it drops the oldest. The SDK's default
# (1024) dropped most of a burst (measured: 2427 of 8000 delivered); 16384 delivered 8000 of 8000,
# and bounds the memory at about 16384 x 200 bytes per client.
MESSAGE_BACKLOG = 65536  # per client: ~7 s of the nine apo topics at 1 kHz (~13 MB of JointState)
SUBPROTOCOL = "foxglove.sdk.v1"  # the WebSocket subprotocol the SDK's server speaks


def loopback_host(host: str) -> str:
    """``host`` if it is a loopback address (or 'localhost'); a ParameterError otherwise."""
    if host == "localhost":
        return "127.0.0.1"
    try:
        if ipaddress.ip_address(host).is_loopback:
            return host
    except ValueError:
        pass
    raise ParameterError(f"{host!r} is not a loopback address: the view serves on this machine only "
                         "(127.0.0.1; to look from elsewhere, tunnel the port, e.g. ssh -L 8765:127.0.0.1:8765)", "--host")


def say(text: str) -> None:
    print(text, file=sys.stderr, flush=True)


class ClientEvents(ServerListener):
    """Counts the clients' subscriptions, arrivals and departures (called from the server's
    threads: it only counts and prints) and answers playback control requests with ``playback``."""

    def __init__(self, playback: Callable | None = None, log: Callable[[str], None] = say):
        self.lock = threading.Lock()
        self.active: dict[int, int] = {}  # client id -> channels it is subscribed to
        self.seen: set[int] = set()
        self.left = 0
        self.most_at_once = 0
        self.subscriptions = 0
        self.playback = playback
        self.log = log

    def on_subscribe(self, client, channel) -> None:
        with self.lock:
            self.subscriptions += 1
            first = client.id not in self.active
            self.active[client.id] = self.active.get(client.id, 0) + 1
            self.seen.add(client.id)
            self.most_at_once = max(self.most_at_once, len(self.active))
            n = len(self.active)
        if first:
            self.log(f"client {client.id} subscribed ({n} connected)")

    def on_unsubscribe(self, client, channel) -> None:
        with self.lock:
            left = client.id in self.active and self.active[client.id] <= 1
            if client.id in self.active:
                self.active[client.id] -= 1
                if left:
                    del self.active[client.id]
                    self.left += 1
            n = len(self.active)
        if left:
            self.log(f"client {client.id} left ({n} connected)")

    def on_playback_control_request(self, request):
        return self.playback(request) if self.playback is not None else None

    def summary(self) -> str:
        with self.lock:
            return (f"clients: {len(self.seen)} seen, at most {self.most_at_once} at once, {self.left} left, "
                    f"{len(self.active)} still connected; {self.subscriptions} subscriptions")


class ViewServer:
    """The Foxglove WebSocket server with one channel per ROS topic.

    Parameters
    ----------
    host, port : str, int
        Where to listen: a loopback address; port 0 takes a free one (``port`` says which).
    name : str
        The server's name, as clients show it.
    backlog : int
        Messages queued per client before the oldest is dropped (``MESSAGE_BACKLOG``).
    playback : callable, optional
        Answers PlaybackControlRequests (bags): enables the PlaybackControl and Time capabilities.
    time_range : (int, int), optional
        [ns] the data's time range, for playback.
    """

    def __init__(self, host: str = DEFAULT_HOST, port: int = DEFAULT_PORT, name: str = "apo_ros view",
                 backlog: int = MESSAGE_BACKLOG, playback: Callable | None = None,
                 time_range: tuple[int, int] | None = None, log: Callable[[str], None] = say):
        host = loopback_host(host)
        if not 0 <= port <= 65535:
            raise ParameterError(f"must be 0..65535, got {port}", "--port")
        if backlog < 1:
            raise ParameterError(f"must be >= 1, got {backlog}", "--backlog")
        self.log = log
        self.context = Context()
        self.events = ClientEvents(playback, log)
        caps = [Capability.PlaybackControl, Capability.Time] if playback is not None else []
        try:
            self.server = foxglove.start_server(name=name, host=host, port=port, capabilities=caps,
                                                server_listener=self.events, context=self.context,
                                                playback_time_range=time_range, message_backlog_size=backlog)
        except RuntimeError as exc:
            why = "is in use (another view or foxglove_bridge?): stop it or choose another --port" \
                if "in use" in str(exc) else f"cannot be served: {exc}"
            raise ParameterError(f"{host}:{port} {why}", "--port") from None
        self.host, self.port = host, self.server.port
        self.channels: dict[str, Channel | None] = {}
        self.counts: dict[str, int] = {}
        self.refused = 0  # messages of topics that have no channel (type not installed)

    @property
    def url(self) -> str:
        return f"ws://{self.host}:{self.port}"

    def add_channel(self, topic: str, type_name: str) -> bool:
        """Advertise ``topic`` (ROS 2 type ``type_name``, e.g. sensor_msgs/msg/JointState) to
        clients; False, with a warning, if the type's definition is not installed."""
        if topic in self.channels:
            return self.channels[topic] is not None
        try:
            schema = Schema(name=type_name, encoding="ros2msg", data=message_definition(type_name).encode())
        except ApoError as exc:
            self.log(f"warning: {topic}: {exc}; not served")
            self.channels[topic] = None
            return False
        self.channels[topic] = Channel(topic, schema=schema, message_encoding="cdr", context=self.context)
        self.counts[topic] = 0
        self.log(f"serving {topic} ({type_name})")
        return True

    def log_message(self, topic: str, data: bytes, log_time_ns: int) -> None:
        """Send one message (CDR bytes) on ``topic``'s channel, stamped ``log_time_ns`` [ns]."""
        channel = self.channels.get(topic)
        if channel is None:
            self.refused += 1
            return
        channel.log(data, log_time=log_time_ns)
        self.counts[topic] += 1

    def summary(self) -> str:
        sent = sum(self.counts.values())
        per = ", ".join(f"{t} {n}" for t, n in self.counts.items())
        extra = f"; {self.refused} messages of topics without a channel" if self.refused else ""
        return f"served {sent} messages on {len(self.counts)} channels ({per}){extra}; {self.events.summary()}"

    def stop(self) -> None:
        self.server.stop()
