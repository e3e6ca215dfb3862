// Independent MCAP reader (@mcap/core + @mcap/support under Node): reads a file the way
// Foxglove's loaders do, checks CRCs, parses every JSON message, prints counts per topic.
// Usage: node validate_mcap.mjs FILE [--stream]   (exit 1 on any error)
import { readFile } from "node:fs/promises";
import { McapIndexedReader, McapStreamReader } from "@mcap/core";
import { loadDecompressHandlers } from "@mcap/support";

const [file, mode] = process.argv.slice(2);
const bytes = new Uint8Array(await readFile(file));
const decompressHandlers = await loadDecompressHandlers();
const counts = {};
const decoder = new TextDecoder();
let messages = 0;
const channels = new Map();

function onMessage(topic, data) {
  JSON.parse(decoder.decode(data)); // every message must be valid JSON
  counts[topic] = (counts[topic] ?? 0) + 1;
  messages += 1;
}

try {
  if (mode === "--stream") {
    const reader = new McapStreamReader({ decompressHandlers, validateCrcs: true });
    reader.append(bytes);
    for (let rec; (rec = reader.nextRecord()); ) {
      if (rec.type === "Channel") channels.set(rec.id, rec);
      if (rec.type === "Message") onMessage(channels.get(rec.channelId).topic, rec.data);
    }
  } else {
    const readable = {
      size: async () => BigInt(bytes.length),
      read: async (offset, length) => bytes.subarray(Number(offset), Number(offset + length)),
    };
    const reader = await McapIndexedReader.Initialize({ readable, decompressHandlers });
    for (const [, ch] of reader.channelsById) {
      if (ch.messageEncoding !== "json") throw new Error(`channel ${ch.topic}: ${ch.messageEncoding}`);
      const schema = reader.schemasById.get(ch.schemaId);
      if (!schema || schema.encoding !== "jsonschema") throw new Error(`channel ${ch.topic}: no JSON schema`);
      JSON.parse(decoder.decode(schema.data));
    }
    for await (const msg of reader.readMessages({ validateCrcs: true })) {
      onMessage(reader.channelsById.get(msg.channelId).topic, msg.data);
    }
  }
  console.log(JSON.stringify({ ok: true, messages, counts }));
} catch (err) {
  console.log(JSON.stringify({ ok: false, error: String(err) }));
  process.exit(1);
}
