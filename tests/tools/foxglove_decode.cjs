// Decode every message of an MCAP file with Foxglove's own libraries, as the Foxglove app does:
// @mcap/core (records, chunks; zstd via fzstd, lz4 absent), @foxglove/rosmsg (ros2msg schema
// text -> definitions) and @foxglove/rosmsg2-serialization (CDR -> objects).
//
//   node tests/tools/foxglove_decode.cjs NODE_MODULES_PARENT FILE.mcap
//
// NODE_MODULES_PARENT: a folder whose node_modules holds those packages (installed by
// tests/fo_robot_sim/test_foxglove_js.py into a cache folder). Prints one JSON object:
// {topics: {topic: {schema, count, failed, first_error}}, messages, failed, schemas_failed}.
'use strict';
const fs = require('fs');
const path = require('path');
const { createRequire } = require('module');
const req = createRequire(path.join(path.resolve(process.argv[2]), 'index.js'));
const { McapStreamReader } = req('@mcap/core');
const { parse } = req('@foxglove/rosmsg');
const { MessageReader } = req('@foxglove/rosmsg2-serialization');
const fzstd = req('fzstd');

const data = fs.readFileSync(process.argv[3]);
const reader = new McapStreamReader({
  decompressHandlers: { zstd: (buf, size) => fzstd.decompress(buf, new Uint8Array(Number(size))) },
  validateCrcs: true,
});
reader.append(new Uint8Array(data.buffer, data.byteOffset, data.byteLength));
const schemas = new Map(), channels = new Map(), readers = new Map();
const out = { topics: {}, messages: 0, failed: 0, schemas_failed: {} };
for (let rec; (rec = reader.nextRecord()) !== undefined;) {
  if (rec.type === 'Schema') {
    schemas.set(rec.id, rec);
  } else if (rec.type === 'Channel') {
    channels.set(rec.id, rec);
    const sc = schemas.get(rec.schemaId);
    const t = out.topics[rec.topic] = out.topics[rec.topic] || { schema: sc ? sc.name : '', count: 0, failed: 0, first_error: '' };
    if (!readers.has(rec.id)) {
      try {
        const defs = parse(new TextDecoder().decode(sc.data), { ros2: true });
        readers.set(rec.id, new MessageReader(defs));
      } catch (e) {
        out.schemas_failed[sc ? sc.name : '?'] = String(e);
        readers.set(rec.id, null);
      }
    }
  } else if (rec.type === 'Message') {
    const ch = channels.get(rec.channelId);
    const t = out.topics[ch.topic];
    out.messages++;
    try {
      const r = readers.get(rec.channelId);
      if (!r) throw new Error('no reader for schema');
      const msg = r.readMessage(rec.data);
      if (msg === undefined || msg === null) throw new Error('decoded to nothing');
      t.count++;
    } catch (e) {
      t.failed++; out.failed++;
      if (!t.first_error) t.first_error = String(e);
    }
  }
}
process.stdout.write(JSON.stringify(out) + '\n');
