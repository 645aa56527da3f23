"""``view BAG``: a recorded bag on the Foxglove WebSocket server, with the SDK's playback control
(play, pause, seek, speed) so that Foxglove's timeline drives it; no ROS.

Every topic of the bag (with ``namespace``: that namespace's and /diagnostics) is advertised at
start with its ros2msg schema; messages go out in log-time order with their log time, paced by
the playback clock: position = where playback stands [ns of log time], advancing with the wall
clock times the speed while playing, frozen while paused. A seek restarts the reader at the
seek time (the first message sent after it is the first one logged at or after it). It starts
paused at the bag's first message. A damaged bag is read up to the damage (apo_ros.io.bag) and
said so; a bag that cannot be read at all is a BagError naming the file and field.
"""
from __future__ import annotations

import math
import signal
import threading
import time
from pathlib import Path
from typing import Callable, Iterator

from foxglove.websocket import PlaybackCommand, PlaybackState, PlaybackStatus

from ..core.topics import in_namespace
from ..io.bag import BagMessage, BagReader
from .server import DEFAULT_HOST, DEFAULT_PORT, MESSAGE_BACKLOG, ViewServer, say

MIN_SPEED, MAX_SPEED = 0.01, 100.0
TIME_EVERY_NS = 1_000_000_000 // 60  # the Time broadcast while playing (~60 Hz, as Foxglove's players do)
BATCH_SECONDS = 0.02  # at most this long logging before control requests get the lock


def clamp_speed(speed: float) -> float:
    if not isinstance(speed, (int, float)) or math.isnan(speed) or speed < MIN_SPEED:
        return MIN_SPEED
    return min(float(speed), MAX_SPEED)


class BagPlayer:
    """Playback state of one bag, shared by every client (any of them may control it).

    Parameters
    ----------
    folder : str or Path
        The bag folder (rosbag2, MCAP).
    namespace : str
        Serve only this namespace's topics and /diagnostics ('' = every topic).
    """

    def __init__(self, folder: str | Path, namespace: str = ""):
        self.reader = BagReader(folder)
        self.topics = {t: info.type for t, info in self.reader.topics.items()
                       if t == "/diagnostics" or in_namespace(t, namespace)}
        self.start_ns, self.end_ns = self.reader.start_ns, self.reader.end_ns
        if self.end_ns <= self.start_ns:  # metadata without a usable range: read it off the messages
            lo, hi = None, 0
            for block, _ in self.reader.blocks(list(self.topics)):
                if len(block):
                    lo = int(block.log_time[0]) if lo is None else lo
                    hi = max(hi, int(block.log_time[-1]))
            self.start_ns, self.end_ns = (lo, hi) if lo is not None else (0, 0)
        self.lock = threading.Lock()
        self.status = PlaybackStatus.Paused
        self.speed = 1.0
        self.position = self.start_ns
        self._anchor: tuple[int, int] | None = None  # (monotonic ns, position) when playing began
        self._iter: Iterator[BagMessage] | None = None
        self._pending: BagMessage | None = None
        self._last_time_sent = -1
        self.sent = 0
        self.seeks = 0
        self.server: ViewServer | None = None

    # --- the playback clock --------------------------------------------------------------------

    def _now(self) -> int:
        if self.status != PlaybackStatus.Playing or self._anchor is None:
            return self.position
        wall, pos = self._anchor
        return pos + int((time.monotonic_ns() - wall) * self.speed)

    def _freeze(self) -> None:
        self.position = min(self._now(), self.end_ns)
        self._anchor = None

    def _seek(self, t_ns: int) -> None:
        t_ns = max(self.start_ns, min(int(t_ns), self.end_ns))
        if self._iter is not None:
            self._iter.close()
        self._iter, self._pending = None, None
        self.position = t_ns
        self.seeks += 1
        if self.status == PlaybackStatus.Ended:
            self.status = PlaybackStatus.Paused
        if self.status == PlaybackStatus.Playing:
            self._anchor = (time.monotonic_ns(), t_ns)

    def state(self, did_seek: bool = False, request_id: str | None = None) -> PlaybackState:
        return PlaybackState(status=self.status, current_time=min(self._now(), self.end_ns),
                             playback_speed=self.speed, did_seek=did_seek, request_id=request_id)

    def control(self, request) -> PlaybackState:
        """Answer a client's PlaybackControlRequest (seek, speed, play or pause)."""
        with self.lock:
            did_seek = request.seek_time is not None
            if did_seek:
                self._seek(request.seek_time)
            speed = clamp_speed(request.playback_speed)
            if speed != self.speed:
                if self.status == PlaybackStatus.Playing:
                    self._freeze()
                    self._anchor = (time.monotonic_ns(), self.position)
                self.speed = speed
            if request.playback_command == PlaybackCommand.Play and self.status == PlaybackStatus.Paused:
                self.status = PlaybackStatus.Playing
                self._anchor = (time.monotonic_ns(), self.position)
            elif request.playback_command == PlaybackCommand.Pause and self.status == PlaybackStatus.Playing:
                self._freeze()
                self.status = PlaybackStatus.Paused
            return self.state(did_seek, request.request_id)

    # --- sending -------------------------------------------------------------------------------

    def attach(self, server: ViewServer) -> None:
        self.server = server
        for topic, type_name in self.topics.items():
            server.add_channel(topic, type_name)

    def step(self) -> float:
        """Send the messages that are due; returns how long [s] to wait before the next step."""
        server = self.server
        with self.lock:
            if self.status != PlaybackStatus.Playing:
                return 0.02
            if self._iter is None:
                self._iter = self.reader.messages(self.topics, start_ns=self.position)
            now = self._now()
            until = time.monotonic() + BATCH_SECONDS
            while True:
                msg = self._pending if self._pending is not None else next(self._iter, None)
                self._pending = None
                if msg is None:  # the end of the bag
                    self._iter = None
                    self.position, self._anchor = self.end_ns, None
                    self.status = PlaybackStatus.Ended
                    server.server.broadcast_time(self.end_ns)
                    server.server.broadcast_playback_state(self.state())
                    if self.reader.damage:
                        server.log(f"warning: {self.reader.damage}; what was intact was served")
                    server.log(f"end of the bag: {self.sent} messages sent so far")
                    return 0.02
                if msg.log_time > now:
                    self._pending = msg
                    wait = (msg.log_time - now) / self.speed * 1e-9
                    break
                server.log_message(msg.topic, msg.data, msg.log_time)
                self.sent += 1
                if time.monotonic() > until:
                    wait = 0.0
                    break
            if now - self._last_time_sent >= TIME_EVERY_NS or now < self._last_time_sent:
                server.server.broadcast_time(min(now, self.end_ns))
                self._last_time_sent = now
            return min(wait, 1.0 / 60)

    def run(self, keep_going: Callable[[], bool]) -> None:
        while keep_going():
            wait = self.step()
            time.sleep(wait)  # 0: yields the lock (and the GIL) to control requests between batches


def serve_bag(folder: str | Path, host: str = DEFAULT_HOST, port: int = DEFAULT_PORT, backlog: int = MESSAGE_BACKLOG,
              namespace: str = "", log: Callable[[str], None] = say) -> int:
    """Serve a bag with playback control until SIGINT or SIGTERM; returns the exit code (0)."""
    player = BagPlayer(folder, namespace)
    server = ViewServer(host, port, f"apo_ros view {Path(folder).name}", backlog, player.control,
                        (player.start_ns, player.end_ns), log)
    player.attach(server)
    stop = threading.Event()
    previous = signal.signal(signal.SIGTERM, lambda *_: stop.set())
    log(f"serving {folder} ({player.reader.message_count} messages, {(player.end_ns - player.start_ns) * 1e-9:.1f} s) "
        f"on {server.url}: paused at the start; play, pause, seek and speed from Foxglove's timeline")
    try:
        player.run(lambda: not stop.is_set())
    except KeyboardInterrupt:
        pass
    finally:
        signal.signal(signal.SIGTERM, previous)
        log(f"{server.summary()}; {player.sent} messages played, {player.seeks} seeks")
        server.stop()
    return 0
