// A reader of nanomrac's recordings that is not nanomrac's: Foxglove's @mcap/core (indexed
// reading: the summary, the chunk indexes, CRCs), fzstd for the chunks, and the file's own
// schemas (omgidl: the IDL text each channel's schema carries) parsed by Foxglove's OMG IDL
// parser and decoded by its CDR reader — what Foxglove does with the file. Prints one JSON
// object: every channel (topic, schema name and encoding, message encoding, count) and, for
// the sample blocks of the run, k, y and u of every valid sample (first_k + i, i < count),
// y and u as the 16 hex digits of their little-endian IEEE 754 bytes (exact: JSON has no -0).
//   node read.cjs FILE.mcap          (run from its directory: require() finds node_modules)
"use strict";
const fs = require("fs");
const { McapIndexedReader } = require("@mcap/core");
const fzstd = require("fzstd");
const { parseIDL } = require("@foxglove/omgidl-parser");
const { MessageReader } = require("@foxglove/omgidl-serialization");

function bits(x) {
  const v = new DataView(new ArrayBuffer(8));
  v.setFloat64(0, x, true);
  return Buffer.from(v.buffer).toString("hex");
}

class FileReadable {
  constructor(handle, size) {
    this.handle = handle;
    this.bytes = size;
  }
  async size() {
    return BigInt(this.bytes);
  }
  async read(offset, length) {
    const buf = new Uint8Array(Number(length));
    const { bytesRead } = await this.handle.read(buf, 0, buf.length, Number(offset));
    if (bytesRead !== buf.length) throw new Error(`short read at ${offset}: ${bytesRead} of ${buf.length}`);
    return buf;
  }
}

async function main() {
  const path = process.argv[2];
  if (!path) throw new Error("usage: node read.cjs FILE.mcap");
  const handle = await fs.promises.open(path, "r");
  const { size } = await handle.stat();
  const reader = await McapIndexedReader.Initialize({
    readable: new FileReadable(handle, size),
    decompressHandlers: { zstd: (data, n) => fzstd.decompress(data, new Uint8Array(Number(n))) },
  });
  const out = { profile: reader.header.profile, library: reader.header.library, channels: {}, samples: [] };
  const decoders = new Map();
  for (const [id, ch] of reader.channelsById) {
    const schema = reader.schemasById.get(ch.schemaId);
    out.channels[ch.topic] = {
      id,
      schema: schema ? schema.name : "",
      schema_encoding: schema ? schema.encoding : "",
      message_encoding: ch.messageEncoding,
      count: 0,
    };
    if (schema && schema.encoding === "omgidl") {
      const text = new TextDecoder().decode(schema.data);
      decoders.set(id, new MessageReader(schema.name, parseIDL(text)));
    }
  }
  for await (const m of reader.readMessages()) {
    const ch = reader.channelsById.get(m.channelId);
    out.channels[ch.topic].count++;
    if (ch.topic !== "nanomrac/samples") continue;
    const b = decoders.get(m.channelId).readMessage(m.data);
    for (let i = 0; i < b.count; i++) out.samples.push([Number(b.first_k) + i, bits(b.y[i]), bits(b.u[i])]);
  }
  await handle.close();
  process.stdout.write(JSON.stringify(out) + "\n");
}

main().catch((e) => {
  process.stderr.write(`read.cjs: ${e.stack || e}\n`);
  process.exit(1);
});
