'use strict';
// N web panels' traffic without N browsers (tests/bench/web_panel_bench.sh: ten Chromium
// windows do not fit beside a 40 kHz loop on the bench's two cores): each client logs in as
// the page does (POST /api/login, the session cookie), opens /ws/live with the page's Origin,
// asks what a page showing a 10 s window asks ({"axis": 0, "bin": 0, "live": true}), takes
// every frame, and every 3 s asks for the run list and the recordings (the page's lists). It
// reads each data frame's header (services/gateway/web_panel.cpp): the latency from the loop's
// publication of its oldest block (plus the block's length) to its arrival here.
//   node live_clients.cjs URL CA.pem N SECONDS OUT.json     (the token from NANOMRAC_WEB_TOKEN)
// OUT.ready is written once every client has had a data frame. SIGHUP starts the figures over (the bench's measured window begins), SIGUSR2 writes OUT and
// ends; else OUT after SECONDS.
const fs = require('fs');
const https = require('https');
const WebSocket = require('ws');

const [url, caPath, nArg, secondsArg, out] = process.argv.slice(2);
const ca = fs.readFileSync(caPath);
const base = new URL(url);
const token = process.env.NANOMRAC_WEB_TOKEN || '';

function post(path, body, cookie) {
  return new Promise((resolve, reject) => {
    const data = JSON.stringify(body);
    const r = https.request({host: base.hostname, port: base.port, path, method: 'POST', ca, agent: false,  // (a connection per call)
      headers: Object.assign({'Content-Type': 'application/json', 'X-Requested-With': 'nanomrac',
        'Content-Length': Buffer.byteLength(data)}, cookie ? {Cookie: cookie} : {})}, (res) => {
      let text = '';
      res.on('data', (c) => { text += c; });
      res.on('end', () => resolve({status: res.statusCode, headers: res.headers, text}));
    });
    r.on('error', reject);
    r.end(data);
  });
}

const all = [];
let framing = 0;  // clients that have had a data frame: OUT.ready once all have
async function client(i, seconds) {
  const login = await post('/api/login', {token});
  if (login.status !== 200) throw new Error('login: HTTP ' + login.status + ' ' + login.text);
  const cookie = String(login.headers['set-cookie']).split(';')[0];
  const stats = {frames: 0, bytes: 0, latency: [], lost: 0, calls: 0, failed: 0, since: Date.now()};
  all.push(stats);
  const ws = new WebSocket('wss://' + base.host + '/ws/live', {ca, headers: {Cookie: cookie, Origin: 'https://' + base.host}});
  ws.binaryType = 'arraybuffer';
  ws.on('open', () => ws.send(JSON.stringify({axis: 0, bin: 0, live: true})));
  ws.on('message', (data, isBinary) => {
    if (!isBinary) return;
    const d = new Float64Array(data);
    if (!stats.frames && ++framing === Number(nArg)) fs.writeFileSync(out + '.ready', 'ready\n');
    stats.frames++;
    stats.bytes += data.byteLength;
    stats.lost += d[8];
    if (d[11] > 0) stats.latency.push(Date.now() - d[11] + (d[15] - 1) / 40);  // ms; 40 samples per ms at 40 kHz
  });
  const lists = setInterval(async () => {
    for (const m of ['ListRuns', 'ListRecordings']) {
      stats.calls++;
      const r = await post('/api/v1/' + m, {page_size: 20}, cookie).catch((e) => ({status: 0, text: String(e)}));
      if (r.status !== 200) { stats.failed++; stats.why = m + ': HTTP ' + r.status + ' ' + String(r.text).slice(0, 120); }
    }
  }, 3000);
  await new Promise((r) => setTimeout(r, 1000 * seconds));
  clearInterval(lists);
  ws.close();
  return stats;
}

function write() {
  const result = {clients: []};
  for (const s of all) {
    const v = s.latency.slice().sort((a, b) => a - b);
    const pct = (p) => (v.length ? v[Math.min(v.length - 1, Math.floor(p * v.length))] : null);
    const secs = (Date.now() - s.since) / 1000;
    result.clients.push({frames_per_s: s.frames / secs, kbytes_per_s: s.bytes / secs / 1000, lost: s.lost,
      calls: s.calls, failed: s.failed, why: s.why, p50: pct(0.5), p99: pct(0.99), max: v.length ? v[v.length - 1] : null});
  }
  if (failure) result.error = failure;
  fs.writeFileSync(out, JSON.stringify(result));
  process.exit(0);
}
let failure = null;
process.on('SIGHUP', () => {
  for (const s of all) Object.assign(s, {frames: 0, bytes: 0, latency: [], lost: 0, calls: 0, failed: 0, since: Date.now()});
});
process.on('SIGUSR2', write);
(async () => {
  const n = Number(nArg), seconds = Number(secondsArg);
  try {
    await Promise.all(Array.from({length: n}, (_, i) => client(i, seconds)));
  } catch (e) {
    failure = String(e && e.stack || e);
  }
  write();
})();
