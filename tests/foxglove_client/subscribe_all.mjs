// Subscribes to every channel a Foxglove WebSocket server advertises, with Foxglove's reference client
// (@foxglove/ws-protocol), and decodes each CDR message with its advertised ros2msg schema
// (@foxglove/rosmsg parses the schema, @foxglove/rosmsg2-serialization reads the CDR).
//
//   node subscribe_all.mjs ws://127.0.0.1:8765 OUT_DIR [--connect-timeout-s 120] [--max-s 300] [--idle-s 8]
//                          [--min-messages 20]
//
// Writes OUT_DIR/channels.json (every channel advertised: topic, encoding, schema name and encoding) and
// OUT_DIR/messages.jsonl: one line per message received, {"topic", "t_ms" (receive time, ms since the
// epoch), "size", "msg" (the decoded message, for ros2msg/cdr channels; uint64 as numbers, NaN as null)}.
// Ends when the server closes the connection, when no message came for --idle-s once --min-messages had
// come, or after --max-s.
import fs from "node:fs";
import path from "node:path";

import rosmsg from "@foxglove/rosmsg";
import rosmsg2 from "@foxglove/rosmsg2-serialization";
import wsProtocol from "@foxglove/ws-protocol";
import WebSocket from "ws";

// CommonJS packages: their exports through the default import
const { parse } = rosmsg;
const { MessageReader } = rosmsg2;
const { FoxgloveClient } = wsProtocol;

const [url, outDir, ...rest] = process.argv.slice(2);
const opt = (name, dflt) => {
  const i = rest.indexOf(name);
  return i >= 0 ? Number(rest[i + 1]) : dflt;
};
const connectTimeoutS = opt("--connect-timeout-s", 120);
const maxS = opt("--max-s", 300);
const idleS = opt("--idle-s", 8);
const minMessages = opt("--min-messages", 20); // the idle end counts only once the graph is streaming
if (!url || !outDir) {
  console.error("usage: node subscribe_all.mjs WS_URL OUT_DIR [--connect-timeout-s S] [--max-s S] [--idle-s S]");
  process.exit(2);
}
fs.mkdirSync(outDir, { recursive: true });
const out = fs.createWriteStream(path.join(outDir, "messages.jsonl"));
const channels = new Map(); // channel id -> {topic, encoding, schemaName, schemaEncoding, reader}
const bySubscription = new Map(); // subscription id -> channel id
let firstMessageAt = null;
let received = 0;
let lastMessageAt = null;
let finished = false;

function jsonable(value) {
  if (typeof value === "bigint") return Number(value);
  if (typeof value === "number") return Number.isFinite(value) ? value : null;
  if (ArrayBuffer.isView(value)) return Array.from(value, jsonable);
  if (Array.isArray(value)) return value.map(jsonable);
  if (value && typeof value === "object") {
    const o = {};
    for (const [k, v] of Object.entries(value)) o[k] = jsonable(v);
    return o;
  }
  return value;
}

function finish(why) {
  if (finished) return;
  finished = true;
  const list = [...channels.entries()].map(([id, c]) => ({
    id, topic: c.topic, encoding: c.encoding, schemaName: c.schemaName, schemaEncoding: c.schemaEncoding,
    decodeError: c.decodeError ?? null, unadvertised: c.unadvertised ?? false, retries: c.retries ?? 0,
  }));
  fs.writeFileSync(path.join(outDir, "channels.json"), JSON.stringify({ url, why, channels: list }, null, 1));
  out.end(() => process.exit(0));
}

function subscribe(client, id) {
  const c = channels.get(id);
  if (!c || c.unadvertised || c.subscribed) return;
  c.subscribed = true;
  bySubscription.set(client.subscribe(id), id);
}

function connect(startedAt) {
  // foxglove-sdk's server (0.30) accepts the protocol only under its newer name, foxglove.sdk.v1; the
  // reference client speaks the same messages and names foxglove.websocket.v1: both are offered
  const ws = new WebSocket(url, ["foxglove.sdk.v1", FoxgloveClient.SUPPORTED_SUBPROTOCOL]);
  const client = new FoxgloveClient({ ws });
  let opened = false;
  client.on("open", () => {
    opened = true;
    console.log(`connected to ${url}`);
  });
  client.on("error", () => {});
  client.on("status", (event) => {
    // "Client ... attempted to subscribe to unknown channel: N": subscribe again shortly
    const m = /unknown channel: (\d+)/.exec(event.message ?? "");
    if (m) {
      const id = Number(m[1]);
      const c = channels.get(id);
      if (c) {
        c.subscribed = false;
        c.retries = (c.retries ?? 0) + 1;
        if (c.retries <= 20) setTimeout(() => subscribe(client, id), 250);
      }
    }
  });
  client.on("close", () => {
    if (!opened) {
      if (Date.now() - startedAt > connectTimeoutS * 1000) {
        console.error(`no server at ${url} within ${connectTimeoutS} s`);
        process.exit(3);
      }
      setTimeout(() => connect(startedAt), 250);
      return;
    }
    finish("the server closed the connection");
  });
  client.on("unadvertise", (ids) => {
    for (const id of ids) {
      const c = channels.get(id);
      if (c) c.unadvertised = true;
      console.log(`unadvertised channel ${id} (${c?.topic})`);
    }
  });
  client.on("advertise", (newChannels) => {
    for (const ch of newChannels) {
      console.log(`advertised channel ${ch.id}: ${ch.topic} (${ch.schemaName}, ${ch.encoding})`);
      const c = { topic: ch.topic, encoding: ch.encoding, schemaName: ch.schemaName,
                  schemaEncoding: ch.schemaEncoding, reader: null };
      if (ch.encoding === "cdr" && ch.schemaEncoding === "ros2msg") {
        try {
          c.reader = new MessageReader(parse(ch.schema, { ros2: true }));
        } catch (e) {
          c.decodeError = `schema: ${e}`;
        }
      }
      channels.set(ch.id, c);
      // subscribed a moment after the advertisement: foxglove-sdk 0.30 advertises a channel created while a
      // client is connected before it can take subscriptions to it (a subscription at once was answered
      // "attempted to subscribe to unknown channel" now and then); a refused one is tried again
      setTimeout(() => subscribe(client, ch.id), 250);
    }
  });
  client.on("message", ({ subscriptionId, data }) => {
    const id = bySubscription.get(subscriptionId);
    const c = channels.get(id);
    if (!c) return;
    const now = Date.now();
    firstMessageAt ??= now;
    lastMessageAt = now;
    received += 1;
    let msg = null;
    if (c.reader) {
      try {
        msg = jsonable(c.reader.readMessage(new Uint8Array(data.buffer, data.byteOffset, data.byteLength)));
      } catch (e) {
        c.decodeError = `message: ${e}`;
      }
    }
    out.write(JSON.stringify({ topic: c.topic, t_ms: now, size: data.byteLength, msg }) + "\n");
  });
}

const started = Date.now();
connect(started);
setInterval(() => {
  const now = Date.now();
  if (now - started > maxS * 1000) finish(`--max-s ${maxS} reached`);
  if (received >= minMessages && now - lastMessageAt > idleS * 1000) finish(`no message for ${idleS} s`);
}, 200);
