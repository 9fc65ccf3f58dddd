// The Foxglove WebSocket client of the tests: Foxglove's own @foxglove/ws-protocol client, as
// the Foxglove app connects to a live source, over Node.js's WebSocket.
//
//   node tools/mcap_check/live.mjs ws://HOST:PORT SECONDS [TOPIC ...]
//
// Subscribes to every channel the server advertises, for SECONDS or until each TOPIC named has
// had a message, and prints one JSON line: {connected, server, channels: {topic: {schema,
// encoding, messages, invalid, first_error}}}. Each message is parsed as JSON and validated
// against the JSON Schema its channel advertises and, for a `foxglove.X` channel, against
// @foxglove/schemas' own X too (the advertised schema must be that one). Exit 0 when it
// connected and no message was invalid, 1 otherwise, 2 on bad usage.

import { createRequire } from "node:module";

import { FoxgloveClient } from "@foxglove/ws-protocol";
import Ajv2020 from "ajv/dist/2020.js";
import Ajv from "ajv";

const require = createRequire(import.meta.url);
const foxglove = require("@foxglove/schemas/jsonschema");

const [url, secondsText, ...wanted] = process.argv.slice(2);
const seconds = Number(secondsText);
if (!url || !Number.isFinite(seconds) || seconds <= 0) {
  console.error("usage: node live.mjs ws://HOST:PORT SECONDS [TOPIC ...]");
  process.exit(2);
}

const ajvFoxglove = new Ajv({ strict: false, allErrors: false });
const ajvOwn = new Ajv2020({ strict: false, allErrors: false });
const text = new TextDecoder();
const report = { connected: false, server: null, channels: {} };
const bySubscription = new Map();

function firstError(validate) {
  const [error] = validate.errors ?? [];
  return error ? `${error.instancePath || "/"} ${error.message}` : "invalid";
}

function validators(channel) {
  const checks = [];
  if (channel.schemaEncoding === "jsonschema" && channel.schema) {
    const advertised = JSON.parse(channel.schema);
    const name = channel.schemaName;
    if (name.startsWith("foxglove.")) {
      const published = foxglove[name.slice("foxglove.".length)];
      if (!published) {
        checks.push(() => `no published Foxglove schema ${name}`);
      } else {
        const validate = ajvFoxglove.compile(published);
        checks.push((message) => (validate(message) ? null : `${name}: ${firstError(validate)}`));
        if (JSON.stringify(published) !== JSON.stringify(advertised)) {
          checks.push(() => `the advertised ${name} is not Foxglove's published one`);
        }
      }
    } else {
      delete advertised.$id; // one validator per channel: the same $id would collide
      const validate = ajvOwn.compile(advertised);
      checks.push((message) => (validate(message) ? null : `${name}: ${firstError(validate)}`));
    }
  }
  return checks;
}

// Foxglove's SDK servers speak the protocol as "foxglove.sdk.v1" (the same messages under a
// new name); the client library still names the old one. Offered both, as the app does.
const ws = new WebSocket(url, ["foxglove.sdk.v1", FoxgloveClient.SUPPORTED_SUBPROTOCOL]);
const client = new FoxgloveClient({ ws });
let finish;
const done = new Promise((resolve) => {
  finish = resolve;
});
const timer = setTimeout(() => finish(), seconds * 1000);

function allHeard() {
  return wanted.length > 0 && wanted.every((t) => (report.channels[t]?.messages ?? 0) > 0);
}

client.on("open", () => {
  report.connected = true;
});
client.on("error", (error) => {
  report.error = String(error?.message ?? error);
});
client.on("serverInfo", (info) => {
  report.server = { name: info.name, capabilities: info.capabilities };
});
client.on("advertise", (channels) => {
  for (const channel of channels) {
    report.channels[channel.topic] = {
      schema: channel.schemaName,
      encoding: channel.encoding,
      messages: 0,
      invalid: 0,
      first_error: null,
    };
    const id = client.subscribe(channel.id);
    bySubscription.set(id, { topic: channel.topic, checks: validators(channel) });
  }
});
client.on("message", ({ subscriptionId, data }) => {
  const channel = bySubscription.get(subscriptionId);
  if (!channel) return;
  const entry = report.channels[channel.topic];
  entry.messages += 1;
  let problem = null;
  try {
    const message = JSON.parse(text.decode(data));
    for (const check of channel.checks) {
      problem = problem ?? check(message);
    }
  } catch (error) {
    problem = `not JSON: ${error.message}`;
  }
  if (problem) {
    entry.invalid += 1;
    entry.first_error = entry.first_error ?? problem;
  }
  if (allHeard()) finish();
});

await done;
clearTimeout(timer);
client.close();
console.log(JSON.stringify(report));
const invalid = Object.values(report.channels).some((c) => c.invalid > 0);
process.exit(report.connected && !invalid ? 0 : 1);
