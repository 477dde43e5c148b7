// An independent Foxglove WebSocket client for tests/rt/foxglove.rs: the protocol's reference client
// (npm @foxglove/ws-protocol, FoxgloveClient) over npm ws, under Node. Prints one JSON line per event.
//
//   node client.mjs subscribe URL SECONDS     every channel; ends at the final /status (state not "running")
//   node client.mjs stall URL SECONDS         subscribes to every channel, then stops reading its socket; after
//                                             SECONDS reads again for 1 s and says how many messages came
//   node client.mjs drop URL SECONDS          subscribes; after 100 messages drops the TCP connection, no close
//   node client.mjs set URL SECONDS JSON      getParameters, then setParameters(JSON: [{name, value}, ...]);
//                                             ends once the answer's status and values are both in (the
//                                             status alone from a server without the parameters capability)
//   node client.mjs legacy URL SECONDS        offers only FoxgloveClient.SUPPORTED_SUBPROTOCOL; says whether
//                                             the handshake was accepted
//
// The Foxglove SDK's server (turret bridge --foxglove) negotiates only `foxglove.sdk.v1` and
// `foxglove.sdk.v1.1`; FoxgloveClient speaks whatever its WebSocket offers, and its own constant
// (`foxglove.websocket.v1`, the protocol's old name) is refused with HTTP 400. So the client offers
// `foxglove.sdk.v1` (inline schemas in advertise), as the current Foxglove app does.
//
// Every value is printed as the exact bytes received (`raw`), never re-serialised: JavaScript's JSON.stringify
// would turn -0 into 0 and the test compares bit for bit.
import wsProtocol from "@foxglove/ws-protocol";
import WebSocket from "ws";

const { FoxgloveClient } = wsProtocol;
const SUBPROTOCOL = "foxglove.sdk.v1";

const [mode, url, secondsText, extra] = process.argv.slice(2);
const seconds = Number(secondsText ?? "30");
const modes = ["subscribe", "stall", "drop", "set", "legacy"];
if (!modes.includes(mode) || !url || !(seconds > 0) || (mode === "set" && !extra)) {
  console.error("usage: client.mjs subscribe|stall|drop|set|legacy URL SECONDS [JSON]");
  process.exit(2);
}
const out = (o) => process.stdout.write(JSON.stringify(o, (_, v) => (typeof v === "bigint" ? v.toString() : v)) + "\n");
let done = false;
const finish = (code) => {
  if (done) return;
  done = true;
  try {
    ws.close();
  } catch {}
  // process.exit once stdout (a file) has taken everything written.
  process.stdout.write("", () => process.exit(code));
};
let received = 0;
setTimeout(() => {
  if (mode === "stall" && !done) {
    // The stall was real only if data was waiting: read what the kernel and the server kept for us.
    ws._socket.resume();
    setTimeout(() => {
      out({ event: "resumed", received });
      finish(0);
    }, 1000);
    return;
  }
  out({ event: "timeout" });
  // The subscriber and a set have an end of their own to reach (the run's final status; the answer).
  finish(mode === "subscribe" || mode === "set" ? 1 : 0);
}, seconds * 1000);

const ws = new WebSocket(url, [mode === "legacy" ? FoxgloveClient.SUPPORTED_SUBPROTOCOL : SUBPROTOCOL]);
if (mode === "legacy") {
  ws.on("open", () => {
    out({ event: "open", protocol: ws.protocol });
    finish(0);
  });
  ws.on("unexpected-response", (_req, res) => {
    out({ event: "refused", status: res.statusCode, offered: FoxgloveClient.SUPPORTED_SUBPROTOCOL });
    finish(0);
  });
  ws.on("error", (e) => {
    out({ event: "error", message: String(e?.message ?? e) });
    finish(0);
  });
} else {
  run();
}

function run() {
  const client = new FoxgloveClient({ ws });
  const topics = new Map(); // subscription id -> topic
  const decoder = new TextDecoder();
  let setStatus = false;
  let setValues = false;
  // A server without the capability answers a set with an error status only.
  let noParameters = false;

  client.on("error", (e) => out({ event: "error", message: String(e?.message ?? e) }));
  client.on("close", () => {
    out({ event: "close" });
    finish(mode === "subscribe" ? 1 : 0);
  });
  client.on("open", () => {
    out({ event: "open", protocol: ws.protocol });
  });
  client.on("serverInfo", (info) => {
    out({ event: "serverInfo", name: info.name, capabilities: info.capabilities });
    noParameters = !info.capabilities.includes("parameters");
    if (mode === "set") {
      // As the app's Parameters panel: read them (where offered), then change.
      if (!noParameters) client.getParameters([], "get-1");
      client.setParameters(JSON.parse(extra), "set-1");
    }
  });
  client.on("status", (s) => {
    out({ event: "status", level: s.level, message: s.message });
    if (mode === "set") {
      setStatus = true;
      if (setValues || noParameters) finish(0);
    }
  });
  client.on("parameterValues", (p) => {
    out({ event: "parameterValues", id: p.id ?? null, parameters: p.parameters });
    if (mode === "set" && p.id === "set-1") {
      setValues = true;
      if (setStatus) finish(0);
    }
  });
  client.on("advertise", (channels) => {
    for (const c of channels) {
      out({
        event: "advertise",
        topic: c.topic,
        encoding: c.encoding,
        schemaName: c.schemaName,
        schemaEncoding: c.schemaEncoding,
        schema: c.schema,
      });
      if (mode !== "set") topics.set(client.subscribe(c.id), c.topic);
    }
    if (mode === "stall") {
      // Stop reading once subscribed: the server's queue for this client fills, and the kernel's socket
      // buffers behind it. The process stays connected until its time is up.
      ws._socket.pause();
      out({ event: "stalled" });
    }
  });
  client.on("message", (m) => {
    received += 1;
    if (mode === "drop" && received === 100) {
      // Gone mid-stream without a close handshake, as a client whose host vanishes.
      out({ event: "dropped", received });
      ws._socket.destroy();
      finish(0);
    }
    if (mode !== "subscribe") return;
    const topic = topics.get(m.subscriptionId);
    const raw = decoder.decode(m.data);
    out({ event: "message", topic, log_time_ns: m.timestamp, raw });
    if (topic === "/status" && JSON.parse(raw).state !== "running") finish(0);
  });
}
