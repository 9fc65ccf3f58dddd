// The second MCAP reader of the tests: Foxglove's own TypeScript MCAP library (the one the
// Foxglove app reads files with) and Foxglove's published message schemas.
//
//   node tools/mcap_check/check.mjs [--allow-truncated] FILE.mcap...
//
// Prints one JSON line per file: {file, complete, ended, messages, channels, errors, warnings}.
// Exit status 0 when no file has an error or a warning, 1 otherwise, 2 on bad usage.
//
// What it checks, record by record in file order (the streaming reader), as the `mcap doctor`
// of Foxglove's CLI does with --strict-message-order, and more:
//  - log_time never decreases across the file (an error: strict message order);
//  - one Schema record per schema (the same name, encoding and data under two ids: a warning),
//    schema id 0 never used, every channel's schema known;
//  - every channel's `sequence` counts 1, 2, 3, ... (a warning where it does not);
//  - a message encoding other than json names its format in the channel's metadata;
//  - every JSON message parses and validates against the schema its channel names: a
//    `foxglove.X` one against @foxglove/schemas' own X (and the schema in the file must be
//    that one, exactly), any other against the JSON Schema in the file;
//  - a whole file (footer and summary) reads again with the indexed reader, message for
//    message, and its Statistics count them right.
// A file cut short (no footer: a killed process) or damaged is an error, unless
// --allow-truncated: then what it holds up to there is checked, `complete` says false and
// `ended` why.

import { open, readFile } from "node:fs/promises";
import { createRequire } from "node:module";

import { McapIndexedReader, McapStreamReader } from "@mcap/core";
import { FileHandleReadable } from "@mcap/nodejs";
import { loadDecompressHandlers } from "@mcap/support";
import Ajv2020 from "ajv/dist/2020.js";
import Ajv from "ajv";

const require = createRequire(import.meta.url);
const foxglove = require("@foxglove/schemas/jsonschema");

const decompressHandlers = await loadDecompressHandlers();
const ajvFoxglove = new Ajv({ strict: false, allErrors: false });
const foxgloveValidators = new Map();
const text = new TextDecoder();

function foxgloveValidator(name) {
  if (!foxgloveValidators.has(name)) {
    const schema = foxglove[name.slice("foxglove.".length)];
    foxgloveValidators.set(name, schema ? ajvFoxglove.compile(schema) : null);
  }
  return foxgloveValidators.get(name);
}

function sameJson(a, b) {
  return JSON.stringify(a) === JSON.stringify(b);
}

function firstError(validate) {
  const [error] = validate.errors ?? [];
  return error ? `${error.instancePath || "/"} ${error.message}` : "invalid";
}

async function check(path, allowTruncated) {
  const report = {
    file: path,
    complete: false,
    ended: null,
    messages: 0,
    channels: 0,
    errors: [],
    warnings: [],
  };
  // A validator per file: files of other versions may give one $id other schemas.
  const ajvOurs = new Ajv2020({ strict: false, allErrors: false });
  const problem = (list, message) => {
    if (list.length < 20) list.push(message);
    else if (list.length === 20) list.push("(more)");
  };
  const error = (m) => problem(report.errors, m);
  const warn = (m) => problem(report.warnings, m);

  const schemas = new Map(); // id -> {name, encoding, data, parsed, validate}
  const schemaKeys = new Map(); // name + encoding + data -> first id
  const channels = new Map(); // id -> {topic, encoding, schema, lastSequence}
  let maxLogTime = 0n;
  let inSummary = false;
  let statistics;

  const reader = new McapStreamReader({ decompressHandlers, validateCrcs: true });
  try {
    reader.append(await readFile(path));
    for (let record; (record = reader.nextRecord()); ) {
      switch (record.type) {
        case "Header":
          if (!record.library) warn("Header.library is empty");
          if (record.profile && !["ros1", "ros2"].includes(record.profile)) {
            warn(`Header.profile ${JSON.stringify(record.profile)} is not a well-known profile`);
          }
          break;
        case "Schema": {
          if (record.id === 0) error("a Schema record with id 0 (reserved)");
          const previous = schemas.get(record.id);
          const data = text.decode(record.data);
          if (previous) {
            if (previous.name !== record.name || previous.data !== data) {
              error(`two different Schema records with id ${record.id}`);
            }
            if (!inSummary) warn(`Schema ${record.id} repeated in the data section`);
            break;
          }
          const key = `${record.name}\u0000${record.encoding}\u0000${data}`;
          if (schemaKeys.has(key)) {
            warn(`schema ${record.name} recorded twice (ids ${schemaKeys.get(key)} and ${record.id})`);
          } else {
            schemaKeys.set(key, record.id);
          }
          const entry = { name: record.name, encoding: record.encoding, data, validate: null };
          if (record.encoding === "jsonschema") {
            let parsed;
            try {
              parsed = JSON.parse(data);
            } catch {
              error(`schema ${record.name} is not JSON`);
            }
            if (parsed !== undefined && record.name.startsWith("foxglove.")) {
              const published = foxglove[record.name.slice("foxglove.".length)];
              if (!published) error(`schema ${record.name} is not one of Foxglove's`);
              else if (!sameJson(parsed, published)) {
                warn(`schema ${record.name} in the file is not Foxglove's published one`);
              }
              entry.validate = foxgloveValidator(record.name);
            } else if (parsed !== undefined) {
              try {
                entry.validate = ajvOurs.compile(parsed);
              } catch (e) {
                error(`schema ${record.name} does not compile: ${e.message}`);
              }
            }
          }
          schemas.set(record.id, entry);
          break;
        }
        case "Channel": {
          if (channels.has(record.id)) {
            if (!inSummary) warn(`Channel ${record.id} repeated in the data section`);
            break;
          }
          const schema = record.schemaId === 0 ? null : schemas.get(record.schemaId);
          if (record.schemaId !== 0 && !schema) {
            error(`channel ${record.topic} names unknown schema ${record.schemaId}`);
          }
          if (record.messageEncoding !== "json" && !record.metadata.get("format")) {
            warn(`channel ${record.topic}: encoding ${record.messageEncoding} with no "format" in its metadata`);
          }
          channels.set(record.id, {
            topic: record.topic,
            encoding: record.messageEncoding,
            schema,
            lastSequence: 0,
          });
          break;
        }
        case "Message": {
          const channel = channels.get(record.channelId);
          if (!channel) {
            error(`a message on channel ${record.channelId} before its Channel record`);
            break;
          }
          report.messages += 1;
          if (record.logTime < maxLogTime) {
            error(
              `log_time ${record.logTime} on ${channel.topic} is less than the latest, ${maxLogTime} (strict message order)`,
            );
          } else {
            maxLogTime = record.logTime;
          }
          if (record.sequence !== channel.lastSequence + 1) {
            warn(
              `${channel.topic}: sequence ${record.sequence} after ${channel.lastSequence} (expected ${channel.lastSequence + 1})`,
            );
          }
          channel.lastSequence = record.sequence;
          if (channel.encoding === "json") {
            let value;
            try {
              value = JSON.parse(text.decode(record.data));
            } catch {
              error(`${channel.topic}: a message that is not JSON`);
              break;
            }
            const validate = channel.schema?.validate;
            if (validate && !validate(value)) {
              error(`${channel.topic} (${channel.schema.name}): ${firstError(validate)}`);
            }
          }
          break;
        }
        case "DataEnd":
          inSummary = true;
          break;
        case "Statistics":
          statistics = record;
          break;
        default:
          break;
      }
    }
    report.complete = reader.done();
  } catch (e) {
    report.ended = `damaged: ${e.message}`;
  }
  report.channels = channels.size;
  if (!report.complete) {
    report.ended ??= "cut short: no footer";
    if (!allowTruncated) error(`the file is ${report.ended}`);
    return report;
  }
  if (statistics && statistics.messageCount !== BigInt(report.messages)) {
    error(`Statistics count ${statistics.messageCount} messages, the file holds ${report.messages}`);
  }
  // The same file through the indexed reader (the summary, the chunk indexes, the message
  // indexes): the way Foxglove opens a local file.
  const handle = await open(path, "r");
  try {
    const indexed = await McapIndexedReader.Initialize({
      readable: new FileHandleReadable(handle),
      decompressHandlers,
    });
    let count = 0;
    let last = 0n;
    for await (const message of indexed.readMessages()) {
      if (message.logTime < last) error("the indexed reader gave messages out of log-time order");
      last = message.logTime;
      count += 1;
    }
    if (count !== report.messages) {
      error(`the indexed reader read ${count} messages, the stream ${report.messages}`);
    }
  } catch (e) {
    error(`the indexed reader failed: ${e.message}`);
  } finally {
    await handle.close();
  }
  return report;
}

const args = process.argv.slice(2);
const allowTruncated = args.includes("--allow-truncated");
const files = args.filter((a) => a !== "--allow-truncated");
if (files.length === 0) {
  console.error("usage: node tools/mcap_check/check.mjs [--allow-truncated] FILE.mcap...");
  process.exit(2);
}
let failed = false;
for (const file of files) {
  const report = await check(file, allowTruncated);
  failed ||= report.errors.length > 0 || report.warnings.length > 0;
  console.log(JSON.stringify(report));
}
process.exit(failed ? 1 : 0);
