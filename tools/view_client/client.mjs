// A Foxglove WebSocket client made of the official packages - @foxglove/ws-protocol (the protocol
// client), @foxglove/rosmsg (parses the advertised ros2msg schema) and
// @foxglove/rosmsg2-serialization (decodes CDR by that schema) - that the tests and the benchmark
// run against `apo_ros view`. It subscribes, decodes every message it receives by the schema the
// server advertised, and reports what it got as JSON lines on stdout; commands come as JSON lines
// on stdin.
//
//   node client.mjs [--url ws://127.0.0.1:8765] [--subscribe REGEX] [--emit REGEX] [--decode]
//                   [--connections N] [--drop K --drop-after-ms MS]
//
// --connections N opens N connections at once; --drop K cuts the last K of them without a close
// handshake (a client that vanishes mid-stream) MS ms after their first message.
//
// Events (stdout): open, serverInfo, status, advertise, msg (topics matching --emit: topic, log
// time t [ns, as a string], sha1 and length of the CDR bytes, the decoded message with --decode),
// state (a PlaybackState), dropped (a connection this client cut on purpose), counts (at the
// end: messages per topic, decode errors, trailing bytes), error, close. Every event names its
// connection (conn). Commands (stdin): {"op": "play", "speed": 10, "seek": "<ns>"} (seek optional;
// a string, as JSON numbers cannot hold a time in ns exactly),
// {"op": "pause"}, {"op": "close"}; "conn" picks the connection (default 0). End of stdin closes.
//
// Playback control: @foxglove/ws-protocol 0.8.0 predates it, so this file writes the
// PlaybackControlRequest (client binary opcode 3) and reads the PlaybackState (server binary
// opcode 5) itself, with the layouts of the Foxglove SDK's protocol module
// (rust/foxglove/src/protocol/common/{client/playback_control_request,server/playback_state}.rs);
// every other message goes through the official client.
import { createHash } from "node:crypto";
import { createInterface } from "node:readline";

import rosmsg from "@foxglove/rosmsg";
import rosmsg2 from "@foxglove/rosmsg2-serialization";
import wsProtocol from "@foxglove/ws-protocol";
import WebSocket from "ws";

const { parse } = rosmsg; // CommonJS packages: their exports come as the default import
const { MessageReader } = rosmsg2;
const { FoxgloveClient } = wsProtocol;

// The Foxglove SDK's server (and foxglove_bridge 3.x) speaks the protocol under this name; it is
// the foxglove.websocket.v1 protocol the official client implements (which leaves the name to the
// socket it is given), with playback control added.
const SUBPROTOCOL = "foxglove.sdk.v1";
const PLAYBACK_CONTROL_REQUEST = 3; // client -> server, binary
const PLAYBACK_STATE = 5; // server -> client, binary
const STATUS = ["playing", "paused", "buffering", "ended"];

function option(name, fallback) {
  const i = process.argv.indexOf(name);
  return i >= 0 && i + 1 < process.argv.length ? process.argv[i + 1] : fallback;
}
const url = option("--url", "ws://127.0.0.1:8765");
const subscribe = new RegExp(option("--subscribe", ".*"));
const emit = new RegExp(option("--emit", "^$"));
const decodeOut = process.argv.includes("--decode");
const connections = Number(option("--connections", "1"));
const drop = Number(option("--drop", "0"));
const dropAfterMs = Number(option("--drop-after-ms", "1000"));

function out(event) {
  process.stdout.write(JSON.stringify(event, (_, v) => {
    if (typeof v === "bigint") return v.toString();
    if (ArrayBuffer.isView(v) && !(v instanceof DataView)) return Array.from(v);
    return v;
  }) + "\n");
}

// The socket the official client is given, with the playback messages it does not know taken out.
class PlaybackAwareSocket {
  constructor(ws, onState) {
    this.ws = ws;
    this.onState = onState;
    this.handler = null;
    ws.onmessage = (event) => {
      const data = event.data;
      if (data instanceof ArrayBuffer && data.byteLength > 0 && new Uint8Array(data)[0] === PLAYBACK_STATE) {
        this.onState(parsePlaybackState(new DataView(data)));
        return;
      }
      if (this.handler) this.handler(event);
    };
  }
  get binaryType() { return this.ws.binaryType; }
  set binaryType(v) { this.ws.binaryType = v; }
  get protocol() { return this.ws.protocol; }
  set onmessage(h) { this.handler = h; }
  set onopen(h) { this.ws.onopen = h; }
  set onclose(h) { this.ws.onclose = h; }
  set onerror(h) { this.ws.onerror = h; }
  close() { this.ws.close(); }
  send(data) { this.ws.send(data); }
}

function parsePlaybackState(view) {
  let o = 1;
  const status = view.getUint8(o); o += 1;
  const currentTime = view.getBigUint64(o, true); o += 8;
  const speed = view.getFloat32(o, true); o += 4;
  const didSeek = view.getUint8(o) !== 0; o += 1;
  const n = view.getUint32(o, true); o += 4;
  const requestId = new TextDecoder().decode(new Uint8Array(view.buffer, view.byteOffset + o, n));
  return { status: STATUS[status] ?? status, current_time: currentTime, speed, did_seek: didSeek, request_id: requestId };
}

function playbackControlRequest(command, speed, seekNs, requestId) {
  const id = new TextEncoder().encode(requestId);
  const buf = new ArrayBuffer(1 + 1 + 4 + 1 + 8 + 4 + id.length);
  const view = new DataView(buf);
  let o = 0;
  view.setUint8(o, PLAYBACK_CONTROL_REQUEST); o += 1;
  view.setUint8(o, command === "pause" ? 1 : 0); o += 1;
  view.setFloat32(o, speed, true); o += 4;
  view.setUint8(o, seekNs === undefined ? 0 : 1); o += 1;
  view.setBigUint64(o, BigInt(seekNs ?? 0), true); o += 8;
  view.setUint32(o, id.length, true); o += 4;
  new Uint8Array(buf, o).set(id);
  return new Uint8Array(buf);
}

function connect(conn) {
  const ws = new WebSocket(url, [SUBPROTOCOL]);
  const socket = new PlaybackAwareSocket(ws, (state) => out({ ev: "state", conn, ...state }));
  const client = new FoxgloveClient({ ws: socket });
  const c = { conn, ws, client, channels: new Map(), subs: new Map(), counts: {}, decodeErrors: 0, trailing: 0,
              closed: false, first: null, speed: 1.0, requests: 0, ready: false, queued: [] };
  client.on("open", () => out({ ev: "open", conn }));
  client.on("serverInfo", (info) => {
    out({ ev: "serverInfo", conn, ...info });
    c.ready = true;
    for (const cmd of c.queued.splice(0)) command(c, cmd);
  });
  client.on("status", (s) => {
    out({ ev: "status", conn, level: s.level, message: s.message });
    // The SDK's server (0.30) sends an advertisement before it records the channel as advertised
    // to that client, so a subscription that comes back fast enough is refused with this status.
    // Subscribe again, once the server has caught up (counted: the "resubscribed" event).
    const m = /Unknown channel ID: (\d+)/.exec(s.message ?? "");
    const ch = m && c.channels.get(Number(m[1]));
    if (ch) setTimeout(() => { out({ ev: "resubscribed", conn, topic: ch.topic }); subscribeTo(ch); }, 50);
  });
  client.on("error", (e) => out({ ev: "error", conn, message: String(e?.message ?? e) }));
  client.on("close", (e) => { c.closed = true; out({ ev: "close", conn, code: e?.code ?? null }); maybeExit(); });
  client.on("advertise", (channels) => {
    for (const ch of channels) {
      c.channels.set(ch.id, ch);
      out({ ev: "advertise", conn, id: ch.id, topic: ch.topic, encoding: ch.encoding, schemaName: ch.schemaName,
            schemaEncoding: ch.schemaEncoding });
      if (subscribe.test(ch.topic)) subscribeTo(ch);
    }
  });
  function subscribeTo(ch) {
    if (ch.encoding !== "cdr" || ch.schemaEncoding !== "ros2msg") {
      out({ ev: "error", conn, message: `${ch.topic}: encoding ${ch.encoding}/${ch.schemaEncoding}, not cdr/ros2msg` });
      return;
    }
    try {
      const reader = new MessageReader(parse(ch.schema, { ros2: true }));
      const id = client.subscribe(ch.id);
      c.subs.set(id, { topic: ch.topic, reader });
      out({ ev: "subscribed", conn, topic: ch.topic, channel: ch.id, subscription: id });
    } catch (e) {
      out({ ev: "error", conn, message: `${ch.topic}: cannot subscribe: ${e.message}` });
    }
  }
  client.on("unadvertise", (ids) => out({ ev: "unadvertise", conn, ids }));
  client.on("message", ({ subscriptionId, timestamp, data }) => {
    const sub = c.subs.get(subscriptionId);
    if (!sub) return;
    c.counts[sub.topic] = (c.counts[sub.topic] ?? 0) + 1;
    let msg = null;
    try {
      msg = sub.reader.readMessage(data);
      // bytes the schema does not account for, beyond the zero padding to 4 bytes that the
      // middleware adds after a message ending in a string
      const extra = data.byteLength - sub.reader.lastReadByteLength();
      const tail = new Uint8Array(data.buffer, data.byteOffset + data.byteLength - Math.max(extra, 0), Math.max(extra, 0));
      if (extra > 3 || tail.some((b) => b !== 0)) c.trailing += 1;
    } catch (e) {
      c.decodeErrors += 1;
      out({ ev: "error", conn, message: `${sub.topic}: cannot decode: ${e.message}` });
    }
    if (c.first === null) {
      c.first = Date.now();
      if (conn >= connections - drop) setTimeout(() => { out({ ev: "dropped", conn, counts: c.counts }); ws.terminate(); }, dropAfterMs);
    }
    if (emit.test(sub.topic)) {
      const bytes = new Uint8Array(data.buffer, data.byteOffset, data.byteLength);
      const e = { ev: "msg", conn, topic: sub.topic, t: timestamp, len: bytes.length,
                  sha: createHash("sha1").update(bytes).digest("hex") };
      if (decodeOut) e.msg = msg;
      out(e);
    }
  });
  return c;
}

const all = Array.from({ length: connections }, (_, k) => connect(k));
let ending = false;

function counts(c) {
  out({ ev: "counts", conn: c.conn, topics: c.counts, decode_errors: c.decodeErrors, trailing: c.trailing });
}

function maybeExit() {
  if (ending && all.every((c) => c.closed)) process.exit(0);
}

function finish() {
  if (ending) return;
  ending = true;
  for (const c of all) {
    counts(c);
    if (!c.closed) c.client.close();
  }
  maybeExit();
  setTimeout(() => process.exit(0), 2000).unref();
}

createInterface({ input: process.stdin }).on("line", (line) => {
  if (!line.trim()) return;
  let cmd;
  try {
    cmd = JSON.parse(line);
  } catch {
    out({ ev: "error", conn: -1, message: `not a command: ${line}` });
    return;
  }
  const c = all[cmd.conn ?? 0];
  if (cmd.op === "close") finish();
  else if (!c) out({ ev: "error", conn: cmd.conn, message: "no such connection" });
  else if (c.ready) command(c, cmd);
  else c.queued.push(cmd); // sent once the server has said hello
}).on("close", finish);

function command(c, cmd) {
  if (cmd.op === "counts") counts(c);
  else if (cmd.op === "play" || cmd.op === "pause") {
    if (cmd.speed !== undefined) c.speed = cmd.speed;
    const id = `req-${++c.requests}`;
    try {
      c.ws.send(playbackControlRequest(cmd.op, c.speed, cmd.seek, id));
      out({ ev: "sent", conn: c.conn, op: cmd.op, speed: c.speed, seek: cmd.seek ?? null, request_id: id });
    } catch (e) {
      out({ ev: "error", conn: c.conn, message: `cannot send ${cmd.op}: ${e.message}` });
    }
  } else out({ ev: "error", conn: c.conn, message: `unknown op ${cmd.op}` });
}
process.on("SIGTERM", finish);
process.on("SIGINT", finish);
