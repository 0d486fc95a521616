// Reads MCAP files with @mcap/core's McapIndexedReader, the reader Foxglove opens an indexed
// file with: the summary's chunk indexes, then each chunk's message indexes, then the messages
// in log-time order; zstd chunks decompressed by @foxglove/wasm-zstd, and each `ros2msg`
// schema parsed by @foxglove/rosmsg and its `cdr` messages decoded by
// @foxglove/rosmsg2-serialization, Foxglove's own. A message counts once decoded, and only
// when its decoded `seq` is the message's MCAP sequence number (nerve records both).
//
//   node tools/mcap-readers/read.mjs FILE.mcap...
//
// Prints one JSON object: for each file either {"reader", "chunks", "messages": {topic: count}}
// or {"reader", "error": "..."}. Exits 0 when every file was read, 1 otherwise.
import { open } from "node:fs/promises";

import { parse } from "@foxglove/rosmsg";
import { MessageReader } from "@foxglove/rosmsg2-serialization";
import zstd from "@foxglove/wasm-zstd";
import { McapIndexedReader } from "@mcap/core";

/** @mcap/core's IReadable over a file: random-access reads, as Foxglove's file source does. */
class FileReadable {
  constructor(handle, size) {
    this.handle = handle;
    this.fileSize = size;
  }

  async size() {
    return this.fileSize;
  }

  async read(offset, length) {
    const buffer = new Uint8Array(Number(length));
    let done = 0;
    while (done < buffer.length) {
      const { bytesRead } = await this.handle.read(
        buffer,
        done,
        buffer.length - done,
        Number(offset) + done,
      );
      if (bytesRead === 0) {
        throw new Error(`read past the end of the file at ${Number(offset) + done}`);
      }
      done += bytesRead;
    }
    return buffer;
  }
}

const decompressHandlers = {
  zstd: (buffer, decompressedSize) => zstd.decompress(buffer, Number(decompressedSize)),
};

async function count(path) {
  const handle = await open(path, "r");
  try {
    const { size } = await handle.stat();
    const reader = await McapIndexedReader.Initialize({
      readable: new FileReadable(handle, BigInt(size)),
      decompressHandlers,
    });
    const messages = {};
    const decoders = new Map();
    // Every channel the summary names, so a channel the reader yields nothing of shows as 0.
    for (const [id, channel] of reader.channelsById) {
      messages[channel.topic] = 0;
      const schema = reader.schemasById.get(channel.schemaId);
      if (schema?.encoding !== "ros2msg" || channel.messageEncoding !== "cdr") {
        throw new Error(`${channel.topic}: not ros2msg schema and cdr messages`);
      }
      const definition = parse(new TextDecoder().decode(schema.data), { ros2: true });
      decoders.set(id, new MessageReader(definition));
    }
    for await (const message of reader.readMessages({ validateCrcs: true })) {
      const channel = reader.channelsById.get(message.channelId);
      const decoded = decoders.get(message.channelId).readMessage(message.data);
      if (BigInt(decoded.seq) !== BigInt(message.sequence)) {
        throw new Error(
          `${channel.topic}: decoded seq ${decoded.seq}, message sequence ${message.sequence}`,
        );
      }
      messages[channel.topic] += 1;
    }
    return { reader: "McapIndexedReader", chunks: reader.chunkIndexes.length, messages };
  } finally {
    await handle.close();
  }
}

const files = process.argv.slice(2);
if (files.length === 0) {
  console.error("usage: node read.mjs FILE.mcap...");
  process.exit(2);
}
await zstd.isLoaded;
const results = {};
let failed = false;
for (const path of files) {
  try {
    results[path] = await count(path);
  } catch (error) {
    failed = true;
    results[path] = { reader: "McapIndexedReader", error: String(error?.message ?? error) };
  }
}
console.log(JSON.stringify(results));
process.exit(failed ? 1 : 0);
