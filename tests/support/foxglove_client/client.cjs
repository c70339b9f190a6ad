'use strict';
// A Foxglove WebSocket client that is not nanomrac's: Foxglove's FoxgloveClient
// (@foxglove/ws-protocol) over the ws package, and Foxglove's OMG IDL parser and CDR reader
// decoding each message with the schema the server advertised for its channel — what
// Foxglove does with a live connection.
//   node client.cjs URL CA.pem TOKEN OUT.json READY_FILE [SECONDS]
// TOKEN '': no Authorization header (a URL with ?ticket=..., as Foxglove's own apps connect).
// NANOMRAC_FOXGLOVE_COUNT=1: the messages counted, not kept (tests/bench/web_panel_bench.sh).
// Subscribes to nanomrac/samples, nanomrac/theta_c, nanomrac/run/summary, loop/status and
// node/status; writes READY_FILE once the loop's and the estimator's status came (the bridge
// hears both); ends SECONDS (default 120) later or 1 s after the summary of the first run
// it saw samples of. OUT: the advertised channels, and that run's samples as
// [k, y, u] (y and u as the 16 hex digits of their little-endian IEEE 754 bytes, as
// tests/support/mcap_reader/read.cjs prints them) and its estimates [k, b0, a1, a0].
const fs = require('fs');
const WebSocket = require('ws');
const { FoxgloveClient } = require('@foxglove/ws-protocol');
const { parseIDL } = require('@foxglove/omgidl-parser');
const { MessageReader } = require('@foxglove/omgidl-serialization');

const [url, caPath, tokenArg, out, readyFile, secondsArg] = process.argv.slice(2);
// TOKEN '-': from NANOMRAC_WEB_TOKEN (not on a command line others can read).
const token = tokenArg === '-' ? process.env.NANOMRAC_WEB_TOKEN || '' : tokenArg;
const countOnly = process.env.NANOMRAC_FOXGLOVE_COUNT === '1';
const WANTED = ['nanomrac/samples', 'nanomrac/theta_c', 'nanomrac/run/summary', 'nanomrac/loop/status', 'nanomrac/node/status'];
// Ready once both the loop's status and the estimator's came through the bridge: its
// participant has discovered both (the samples' writer and theta_c's).
const heard = new Set();

function bits(x) {
  const v = new DataView(new ArrayBuffer(8));
  v.setFloat64(0, x, true);
  return Buffer.from(v.buffer).toString('hex');
}

const result = { channels: [], samples: [], estimates: [], run: 0, messages: 0, summary: null, fields: {} };
let finished = false;
function finish(error) {
  if (finished) return;
  finished = true;
  if (error) result.error = String(error && error.stack || error);
  fs.writeFileSync(out, JSON.stringify(result));
  process.exit(0);
}
setTimeout(() => finish(result.run ? null : 'no run seen within the time'), 1000 * Number(secondsArg || 120));

const ws = new WebSocket(url, [FoxgloveClient.SUPPORTED_SUBPROTOCOL], {
  ca: fs.readFileSync(caPath),
  headers: token ? { Authorization: 'Bearer ' + token } : {},
});
ws.on('unexpected-response', (req, res) => finish('the server refused the connection: HTTP ' + res.statusCode));
const client = new FoxgloveClient({ ws });
const subs = new Map();  // subscription id -> {topic, reader}
client.on('error', (e) => finish(e));
client.on('close', () => finish(result.run ? null : 'closed before a run'));
client.on('advertise', (channels) => {
  for (const ch of channels) {
    result.channels.push({ id: ch.id, topic: ch.topic, encoding: ch.encoding, schemaName: ch.schemaName,
                           schemaEncoding: ch.schemaEncoding, schemaLength: ch.schema.length });
    if (!WANTED.includes(ch.topic)) continue;
    const reader = new MessageReader(ch.schemaName, parseIDL(ch.schema));
    subs.set(client.subscribe(ch.id), { topic: ch.topic, reader });
  }
});
client.on('message', ({ subscriptionId, data }) => {
  const s = subs.get(subscriptionId);
  if (!s) return;
  result.messages++;
  const m = s.reader.readMessage(new Uint8Array(data.buffer, data.byteOffset, data.byteLength));
  if (!result.fields[s.topic]) {  // the decoded message's fields (and of its first nested element)
    result.fields[s.topic] = Object.keys(m);
    if (m.slots && m.slots.length) result.fields[s.topic + '.slots'] = Object.keys(m.slots[0]);
  }
  const run = Number(m.run_id);
  if (s.topic === 'nanomrac/loop/status' || s.topic === 'nanomrac/node/status') {
    heard.add(s.topic === 'nanomrac/loop/status' ? 'mrac-loop' : String(m.node));
    if (heard.has('mrac-loop') && heard.has('mrac-estimator') && !fs.existsSync(readyFile)) fs.writeFileSync(readyFile, 'ready\n');
    return;
  }
  if (s.topic === 'nanomrac/samples') {
    if (!result.run) result.run = run;
    if (run !== result.run || Number(m.axis) !== 0) return;
    if (countOnly) { result.sample_count = (result.sample_count || 0) + m.count; return; }
    for (let i = 0; i < m.count; i++) result.samples.push([Number(m.first_k) + i, bits(m.y[i]), bits(m.u[i])]);
  } else if (s.topic === 'nanomrac/theta_c') {
    if (run !== result.run || Number(m.axis || 0) !== 0 || countOnly) return;
    for (let i = 0; i < m.count; i++) {
      const t = m.slots[i];
      result.estimates.push([Number(t.k), t.b0, t.a1, t.a0]);
    }
  } else if (run === result.run && result.run) {
    result.summary = { run, samples: Number(m.samples), blocks: Number(m.blocks_published) };
    setTimeout(() => finish(null), 1000);
  }
});
