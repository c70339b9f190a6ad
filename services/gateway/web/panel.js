'use strict';
// The stage's web panel (services/gateway/web_panel.hpp, docs/web.md). Live data from
// /ws/live, 40 binary frames a second: each 5 ms block of the axis shown as its min/max
// envelope [k0, n, r_lo, r_hi, y_lo, y_hi, ym_lo, ym_hi, e_lo, e_hi], and as envelopes of
// `bin` samples when a short window asks for finer detail, the estimates [k, b0, a1, a0]; and
// the stage's status as JSON. The plots merge envelopes into pixel columns (every sample inside
// its column's band), the finest that cover each part of the window. Controls
// are the gRPC API's calls (POST /api/v1/{Method}); the gateway decides what a role may do:
// a viewer sees no controls, and a call the page makes anyway is refused by the server, its
// reason shown. window.nanomracPanel lets a test read what the page holds and what it drew.

const FS_DEFAULT = 40000;
const KEEP_S = 600;                       // envelopes kept: 10 minutes
const KEEP_FINE_S = 12;                   // fine envelopes kept: the longest window that uses them, and some
const BLOCK = 200;                        // samples per block (one envelope of P.env)
const HEADER = 16, ENV = 10;              // a data frame's header and an envelope, in doubles
const P = {
  env: [], fine: [], est: [], run: 0, axis: 0, bin: 0, status: null, me: null, lease: null, lost: 0,
  dirty: true, arrivals: [], latency: [], parts: [], estLatency: [],
  fs: FS_DEFAULT, windowS: 10, draws: 0, drawTimes: [], plotted: [], plant: null, messages: [],
  scan: {run: 0, lines: [], next: 0, rows: 0},
};

function $(id) { return document.getElementById(id); }
// Text set only when it changes (a change repaints its part of the page).
function setText(id, v) { const e = $(id); if (e.textContent !== v) e.textContent = v; }
// The plots' contexts: low-latency (drawn to the screen without waiting for the page's own
// compositing: less work per frame, a frame sooner), opaque.
function context(canvas) { return canvas.getContext('2d', {desynchronized: true, alpha: false}); }
function say(text, isError = true) {
  const m = $('message');
  m.textContent = text;
  m.className = isError ? 'error' : '';
  P.messages.push(text);
}
function requestId() {
  return (crypto.randomUUID ? crypto.randomUUID() : String(Date.now()) + Math.random()).slice(0, 64);
}

// A unary call of nanomrac.lab.v1.Lab through the gateway (JSON in and out).
async function api(method, body = {}) {
  const r = await fetch('/api/v1/' + method, {
    method: 'POST',
    headers: {'Content-Type': 'application/json', 'X-Requested-With': 'nanomrac'},
    body: JSON.stringify(body),
  });
  const j = await r.json().catch(() => ({}));
  if (!r.ok) {
    const e = new Error(method + ': ' + (j.code || r.status) + ': ' + (j.message || r.statusText));
    e.code = j.code;
    throw e;
  }
  return j;
}
async function control(method, body) {
  try {
    const j = await api(method, body);
    say(method + ': done', false);
    return j;
  } catch (e) {
    say(e.message);
    return null;
  }
}

// ---------------------------------------------------------------- live data
// The fine envelopes' samples for the window shown: the largest divisor of a block's samples
// no wider than one pixel column (0: the blocks' envelopes are fine enough).
function binFor(windowS, width) {
  const perColumn = windowS * P.fs / Math.max(1, width);
  if (perColumn >= BLOCK) return 0;
  let best = 1;
  for (let d = 1; d <= BLOCK; ++d) if (BLOCK % d === 0 && d <= perColumn) best = d;
  return best;
}
// A page in the background gets nothing (Chromium runs a hidden tab's handlers late: its
// frames queued, seconds behind); seen again, it gets the run's last 12 s at once.
function tellServer() {
  const bin = binFor(P.windowS, $('plot-track').width);
  if (P.ws && P.ws.readyState === 1) P.ws.send(JSON.stringify({axis: P.axis, bin, live: document.visibilityState === 'visible'}));
  P.bin = bin;
}

// Takes a data frame in; returns when the gateway sent it (ms since the Unix epoch).
function takeData(buf) {
  const d = new Float64Array(buf);
  if (d[0] !== 1 || d.length < HEADER) return 0;
  const run = d[1], axis = d[2], nEnv = d[4], nFine = d[5], nEst = d[6];
  if (!P.run && axis === P.axis) P.run = run;  // its run's first frame missed: this one's
  if (run !== P.run || axis !== P.axis) return d[14];
  let o = HEADER;
  for (let i = 0; i < nEnv; ++i, o += ENV) P.env.push(Array.from(d.subarray(o, o + ENV)));
  for (let i = 0; i < nFine; ++i, o += ENV) P.fine.push(Array.from(d.subarray(o, o + ENV)));
  for (let i = 0; i < nEst; ++i, o += 4) P.est.push(Array.from(d.subarray(o, o + 4)));
  P.lost += d[8];
  P.droppedBlocks = d[9];
  P.droppedFrames = d[10];
  // For the latency to the plot: the loop's publication of the frame's oldest block (its first
  // sample was taken d[15] - 1 sample periods before it) and the estimator's of its oldest
  // estimate, measured when the frame is drawn.
  if (d[11] > 0 || d[13] > 0)
    P.arrivals.push({block: d[11], first: (d[15] - 1) / P.fs * 1000, est: d[13], sent: d[14], at: Date.now()});
  const keep = KEEP_S * P.fs / BLOCK;
  if (P.env.length > 1.1 * keep) P.env.splice(0, P.env.length - keep);
  if (P.est.length > 1.1 * keep) P.est.splice(0, P.est.length - keep);
  if (P.fine.length && P.env.length) {
    const kMin = P.env[P.env.length - 1][0] - KEEP_FINE_S * P.fs;
    let a = 0;
    while (a < P.fine.length && P.fine[a][0] < kMin) ++a;
    if (a > 1000) P.fine.splice(0, a);
  }
  P.dirty = true;
  return d[14];
}

function connect() {
  const ws = new WebSocket('wss://' + location.host + '/ws/live');
  ws.binaryType = 'arraybuffer';
  ws.onopen = () => tellServer();
  ws.onmessage = (ev) => {
    if (typeof ev.data !== 'string') {
      // Drawn at once when the frame is fresh; a page behind (frames sent more than 40 ms ago
      // still coming in) only takes them in, drawing on the next animation frame: it catches
      // up instead of drawing every frame late.
      if (Date.now() - takeData(ev.data) < 40) render(performance.now());
      return;
    }
    const m = JSON.parse(ev.data);
    if (m.t === 'run') {
      P.run = m.run;
      P.env = [];
      P.fine = [];
      P.est = [];
      P.dirty = true;
    } else if (m.t === 'status') {
      P.status = m.status;
      showStatus(m.status);
    } else if (m.t === 'error') {
      say(m.code + ': ' + m.message);
    }
  };
  ws.onclose = () => setTimeout(connect, 1000);
  P.ws = ws;
}

function showStatus(s) {
  const state = (s.state || '').replace(/^(NODE_)?(STATE_)?/, '').toLowerCase();  // NODE_ACTIVE: active
  const b = $('state');
  b.textContent = state + (s.fault && s.fault !== 'FAULT_NONE' ? ' (' + s.fault.replace('FAULT_', '').toLowerCase() + ')' : '');
  b.className = 'badge ' + state;
  setText('reason', String(s.reason || ''));
  setText('run', String(s.run ? s.run + (s.run_active ? ' (active)' : '') : '—'));
  setText('time', String(Number(s.run_time_s).toFixed(2) + ' s'));
  setText('rmse', String((1000 * s.rmse_um).toFixed(2) + ' nm'));
  setText('maxerr', String((1000 * s.max_err_um).toFixed(2) + ' nm'));
  const c = s.counters || {};
  setText('applied', String(c.theta_sequence || 0));
  setText('refused', String(c.theta_refusals || 0));
  const late = (c.late_histogram || []).map(Number);
  $('late').textContent = late.length ? late.slice(1).reduce((a, b) => a + b, 0) + ' of ' +
      late.reduce((a, b) => a + b, 0) + ' (>= 1 us late); overruns ' + (c.overruns || 0) : '—';
  setText('estimator', String(s.estimator_alive ? 'alive' : 'not heard'));
  const l = s.lease || {};
  setText('lease', String(l.held ? l.holder + ' (' + Math.round(l.expires_in_s) + ' s)' : 'free'));
  setText('lost', String(P.lost));
}

// ---------------------------------------------------------------- plots
// The envelopes of the window merged into columns of the canvas: [{k0, k1, lo[4], hi[4]}]; the
// fine envelopes where they reach, the blocks' before them.
function columns(width) {
  const env = P.env;
  if (!env.length) return [];
  const last = env[env.length - 1];
  const kEnd = last[0] + last[1];
  const span = P.windowS * P.fs;
  const kStart = kEnd - span;
  const cols = [];
  let cur = null;
  const fold = (e) => {
    const c = Math.floor((e[0] - kStart) / span * width);
    if (!cur || cur.c !== c) {
      if (cur) cols.push(cur);
      cur = {c, k0: e[0], k1: e[0] + e[1], lo: [e[2], e[4], e[6], e[8]], hi: [e[3], e[5], e[7], e[9]]};
    } else {
      cur.k0 = e[0];
      for (let ch = 0; ch < 4; ++ch) {
        cur.lo[ch] = Math.min(cur.lo[ch], e[2 + 2 * ch]);
        cur.hi[ch] = Math.max(cur.hi[ch], e[3 + 2 * ch]);
      }
    }
  };
  // The fine ones: only if they end where the blocks do (none lost at the end).
  let before = kEnd;
  const fine = P.fine;
  if (P.bin && fine.length && fine[fine.length - 1][0] + fine[fine.length - 1][1] === kEnd) {
    for (let i = fine.length - 1; i >= 0; --i) {
      const e = fine[i];
      if (e[0] + e[1] <= kStart) { before = kStart; break; }
      if (e[0] + e[1] > before) continue;  // out of order (a bin change): never twice
      fold(e);
      before = e[0];
    }
  }
  for (let i = env.length - 1; i >= 0; --i) {
    const e = env[i];
    if (e[0] + e[1] <= kStart) break;
    if (e[0] + e[1] > before) continue;
    fold(e);
  }
  if (cur) cols.push(cur);
  cols.reverse();
  return cols.map((c) => ({...c, kStart, span}));
}

function percentile(v, p) {
  if (!v.length) return null;
  const s = v.slice().sort((a, b) => a - b);
  return s[Math.min(s.length - 1, Math.floor(p * s.length))];
}

function range(cols, chans) {
  let lo = Infinity, hi = -Infinity;
  for (const c of cols) for (const ch of chans) { lo = Math.min(lo, c.lo[ch]); hi = Math.max(hi, c.hi[ch]); }
  if (!isFinite(lo)) return [-1, 1];
  if (hi - lo < 1e-9) { lo -= 1e-3; hi += 1e-3; }
  const pad = 0.05 * (hi - lo);
  return [lo - pad, hi + pad];
}

function axes(g, w, h, lo, hi, label) {
  g.fillStyle = '#fff'; g.fillRect(0, 0, w, h);  // (opaque: no clearRect)
  g.strokeStyle = '#ddd';
  g.fillStyle = '#777';
  g.font = '11px sans-serif';
  for (let i = 0; i <= 4; ++i) {
    const y = h - (i / 4) * h;
    g.beginPath(); g.moveTo(0, y); g.lineTo(w, y); g.stroke();
    g.fillText((lo + (i / 4) * (hi - lo)).toPrecision(3) + (label || ''), 2, Math.max(10, y - 2));
  }
}

function drawBands(canvas, cols, chans, colours) {
  const g = context(canvas);
  const w = canvas.width, h = canvas.height;
  const [lo, hi] = range(cols, chans);
  axes(g, w, h, lo, hi, ' um');
  const ys = (v) => h - (v - lo) / (hi - lo) * h;
  // A rectangle per column on whole pixels (fillRect's fast path; one path of thousands of
  // rectangles, or spans written into an image, rasterised several times slower in software).
  chans.forEach((ch, i) => {
    g.fillStyle = colours[i];
    for (const c of cols) {
      const x0 = Math.floor((c.k0 - c.kStart) / c.span * w), x1 = Math.ceil((c.k1 - c.kStart) / c.span * w);
      const top = Math.floor(ys(c.hi[ch])), bottom = Math.ceil(ys(c.lo[ch]));
      g.fillRect(x0, top, Math.max(1, x1 - x0), Math.max(1, bottom - top));
    }
  });
}

function drawEstimates(canvas) {
  const g = context(canvas);
  const w = canvas.width, h = canvas.height;
  g.fillStyle = '#fff'; g.fillRect(0, 0, w, h);  // (opaque: no clearRect)
  if (!P.est.length || !P.plant) return;
  const kEnd = P.est[P.est.length - 1][0];
  const span = Math.max(P.windowS, 1) * P.fs;
  const names = ['b0', 'a1', 'a0'], colours = ['#c33', '#36c', '#393'];
  const ref = P.plant.before;
  // Each estimate over the stage's value without the payload (1 = that value); the window's
  // estimates from a binary search, at most two per pixel column drawn.
  let lo = Infinity, hi = -Infinity;
  let a = 0, b = P.est.length;
  while (a < b) { const m = (a + b) >> 1; if (P.est[m][0] > kEnd - span) b = m; else a = m + 1; }
  const all = P.est.slice(a);
  const step = Math.max(1, Math.floor(all.length / (2 * w)));
  const pts = step === 1 ? all : all.filter((e, i) => i % step === 0 || i === all.length - 1);
  for (const e of pts) for (let i = 0; i < 3; ++i) { const v = e[1 + i] / ref[names[i]]; lo = Math.min(lo, v); hi = Math.max(hi, v); }
  for (const p of [P.plant.before, P.plant.after])
    for (const n of names) { const v = p[n] / ref[n]; lo = Math.min(lo, v); hi = Math.max(hi, v); }
  const pad = 0.05 * (hi - lo || 1);
  lo -= pad; hi += pad;
  axes(g, w, h, lo, hi, '');
  const ys = (v) => h - (v - lo) / (hi - lo) * h;
  const xs = (k) => (k - (kEnd - span)) / span * w;
  names.forEach((n, i) => {
    g.strokeStyle = colours[i];
    g.setLineDash([4, 4]);
    for (const p of [P.plant.before, P.plant.after]) {
      g.beginPath(); g.moveTo(0, ys(p[n] / ref[n])); g.lineTo(w, ys(p[n] / ref[n])); g.stroke();
    }
    g.setLineDash([]);
    g.beginPath();
    pts.forEach((e, j) => { const x = xs(e[0]), y = ys(e[1 + i] / ref[n]); if (j) g.lineTo(x, y); else g.moveTo(x, y); });
    g.stroke();
    g.fillStyle = colours[i];
    g.fillText(n, w - 40, 14 + 13 * i);
  });
}

function drawScan() {
  const sc = P.scan;
  if (!sc.lines.length) return;
  for (const [id, key] of [['scan-trace', 'trace_meas'], ['scan-retrace', 'retrace_meas']]) {
    const canvas = $(id);
    const g = context(canvas);
    const px = sc.lines[0][key].length, rows = sc.rows;
    if (canvas.width !== px || canvas.height !== rows) { canvas.width = px; canvas.height = rows; }
    let lo = Infinity, hi = -Infinity;
    for (const l of sc.lines) for (const v of l[key]) if (typeof v === 'number') { lo = Math.min(lo, v); hi = Math.max(hi, v); }
    const img = g.createImageData(px, rows);
    for (const l of sc.lines) {
      const r = rows - 1 - l.row;
      l[key].forEach((v, i) => {
        const q = typeof v === 'number' && hi > lo ? Math.round(255 * (v - lo) / (hi - lo)) : 0;
        const o = 4 * (r * px + i);
        img.data[o] = q; img.data[o + 1] = Math.round(0.8 * q); img.data[o + 2] = 60; img.data[o + 3] = 255;
      });
    }
    g.putImageData(img, 0, 0);
  }
}

// Drawn when something changed: at once when a frame of data comes (its latency to the plot
// is not also the wait for the next animation frame), else on the next animation frame (the
// window, the axis, the page seen again): at the data's rate, 40 frames a second in a run.
function frame(now) {
  requestAnimationFrame(frame);
  render(now);
}
function render(now) {
  if (!P.dirty) return;
  P.dirty = false;
  const track = $('plot-track'), error = $('plot-error');
  const cols = columns(track.width);
  P.plotted = cols;
  drawBands(track, cols, [0, 2, 1], ['#aaa', '#36c', '#c33']);
  drawBands(error, cols, [3], ['#c33']);
  drawEstimates($('plot-est'));
  drawScan();
  // Each frame's oldest sample, from its acquisition to its plot (this machine's clock and
  // the gateway's are the same clock when the page runs on the gateway's host; elsewhere
  // they differ by the clocks' offset).
  // The wall clock (Date.now(): the gateway's system clock's; performance.timeOrigin + now
  // drifted from it by up to seconds here, a monotonic clock's origin).
  const wall = Date.now();
  for (const a of P.arrivals) {
    if (a.block > 0) {
      P.latency.push(wall - a.block + a.first);
      // Its parts: in the gateway (to the frame's sending), on the way (to the page's message
      // handler), in the page (to the drawing).
      P.parts.push([a.sent - a.block + a.first, a.at - a.sent, wall - a.at]);
    }
    if (a.est > 0) P.estLatency.push(wall - a.est);
  }
  P.arrivals = [];
  if (P.latency.length > 4000) P.latency.splice(0, P.latency.length - 4000);
  if (P.parts.length > 4000) P.parts.splice(0, P.parts.length - 4000);
  if (P.estLatency.length > 4000) P.estLatency.splice(0, P.estLatency.length - 4000);
  P.draws += 1;
  P.drawTimes.push(now);
  while (P.drawTimes.length && now - P.drawTimes[0] > 1000) P.drawTimes.shift();
  const p99 = percentile(P.latency, 0.99);
  setText('fps', String(P.drawTimes.length + ' frames/s' + (p99 === null ? '' : ', latency p99 ' + p99.toFixed(0) + ' ms')));
}

// ---------------------------------------------------------------- lists, scans, controls
// What a run was: an identification by its excitation (its preset's duration is not used), a
// run from a gateway preset by that preset and version, else its built-in preset and kind.
function experimentOf(r) {
  const sp = r.spec || {};
  const kind = (sp.reference || 'REFERENCE_TRIANGLE').replace('REFERENCE_', '').toLowerCase();
  if (kind === 'excitation') {
    const ex = (sp.excitation || 'EXCITATION_KIND_MULTISINE').replace('EXCITATION_KIND_', '').toLowerCase();
    return 'identification: ' + (ex === 'unspecified' ? 'multisine' : ex) + ' ' + (sp.excitation_amplitude || '') +
      (sp.open_loop === false ? ' um, closed loop' : ' V, open loop') + ', ' + (sp.f_lo_hz || '') + '-' + (sp.f_hi_hz || '') + ' Hz';
  }
  const base = r.preset ? r.preset + ' v' + r.preset_version : (sp.preset || '');
  // Each kind by what sets its length (a raster's lines, a move's profile, a table's points),
  // the triangle and the sine by their duration.
  if (kind === 'raster') return base + ': raster ' + (sp.lines || '') + ' x ' + (sp.pixels || '') + ' at ' + (sp.fr_hz || '') + ' Hz';
  if (kind === 'move') return base + ': move ' + (sp.move_axis || 'STAGE_AXIS_X').replace('STAGE_AXIS_', '').toLowerCase() +
    ' ' + (sp.distance_um || '') + ' um' + (sp.step ? ' (step)' : '');
  if (kind === 'table') return base + ': tables';
  return base + (kind === 'sine' ? ' (sine)' : '') + (sp.duration_s ? ', ' + sp.duration_s + ' s' : ', until stopped');
}

async function refreshLists() {
  try {
    const runs = await api('ListRuns', {page_size: 20});
    $('run-list').replaceChildren(...(runs.runs || []).map((r) => {
      const tr = document.createElement('tr');
      const s = r.summary || {};
      const n = r.notes || {};
      for (const v of [r.name, experimentOf(r), r.active ? 'active' : (s.end || '').replace('RUN_END_', '').toLowerCase(),
        s.samples || '', s.rmse_um !== undefined && !r.active ? Number(s.rmse_um).toPrecision(4) : '',
        n.sample || '', (n.tags || []).join(', '), s.reason || '']) {
        const td = document.createElement('td');
        td.textContent = v;
        tr.append(td);
      }
      return tr;
    }));
    const recs = await api('ListRecordings', {page_size: 20}).catch(() => ({recordings: []}));
    $('recording-list').replaceChildren(...(recs.recordings || []).map((r) => {
      const tr = document.createElement('tr');
      const a = document.createElement('a');
      a.href = '/api/recordings/' + encodeURIComponent(r.file_name);
      a.textContent = r.file_name;
      a.download = r.file_name;
      const cells = [a, String(r.size_bytes), r.complete ? 'yes' : (r.recording ? 'recording' : 'no')];
      for (const v of cells) { const td = document.createElement('td'); td.append(v); tr.append(td); }
      return tr;
    }));
  } catch (e) {
    say(e.message);
  }
}

async function refreshScan() {
  const s = P.status;
  if (!s || !s.run) return;
  try {
    // A run's reference does not change: asked once per run.
    if (P.scanOf !== s.run) {
      P.runInfo = await api('GetRun', {name: s.run});
      P.scanOf = s.run;
    }
    const run = P.runInfo;
    if (((run.spec || {}).reference || '') !== 'REFERENCE_RASTER') { $('scan-figure').hidden = true; return; }
    if (P.scan.run === run.run_id && P.scan.next >= Number(run.spec.lines || 0) * Math.max(1, Number(run.spec.frames || 1)) &&
        !s.run_active) return;
    $('scan-figure').hidden = false;
    if (P.scan.run !== run.run_id) P.scan = {run: run.run_id, lines: [], next: 0, rows: (run.spec || {}).lines || 1};
    const sc = await api('GetScan', {run: s.run, lines: true, from_line: P.scan.next});
    for (const l of sc.lines || []) {
      P.scan.lines.push(l);
      P.scan.next = Math.max(P.scan.next, Number(l.line || 0) + 1);
      P.dirty = true;  // drawn on the next animation frame (a finished scan gets no data frames)
    }
    const rows = Number((run.spec || {}).lines || 1);
    P.scan.rows = rows;
    P.scan.lines = P.scan.lines.filter((l) => Number(l.frame || 0) === Number((P.scan.lines.at(-1) || {}).frame || 0));
    $('scan-caption').textContent = 'scan ' + s.run + ': line ' + (sc.lines_done || 0) + ' of ' + (sc.lines_total || 0) +
        ', trace and retrace by measured position';
  } catch (e) {
    // not a scan, or gone: nothing to draw
  }
}

async function plantOf(axis) {
  const r = await fetch('/api/plant?axis=' + axis, {headers: {'X-Requested-With': 'nanomrac'}});
  if (r.ok) P.plant = await r.json();
}

function leaseLoop() {
  setInterval(async () => {
    if (!P.lease) return;
    try {
      await api('RenewLease', {lease_id: P.lease, ttl_s: 30});
    } catch (e) {
      P.lease = null;
      say('the lease was lost: ' + e.message);
    }
  }, 10000);
}

function wireControls() {
  $('lease-take').onclick = async () => {
    const l = await control('AcquireLease', {ttl_s: 30});
    if (l) P.lease = l.lease_id;
  };
  $('lease-release').onclick = async () => {
    if (P.lease) await control('ReleaseLease', {lease_id: P.lease});
    P.lease = null;
  };
  $('start').onclick = () => control('StartRun', {request_id: requestId(),
    spec: {preset: $('preset').value, duration_s: Number($('duration').value)}});
  $('stop').onclick = () => control('StopRun', {request_id: requestId()});
  $('abort').onclick = () => control('Abort', {request_id: requestId()});
  $('payload-on').onclick = () => control('SetPayload', {request_id: requestId(), payload: true});
  $('payload-off').onclick = () => control('SetPayload', {request_id: requestId(), payload: false});
  $('scan').onclick = () => control('StartRun', {request_id: requestId(), spec: {preset: 'stationary-1',
    reference: 'REFERENCE_RASTER', lines: Number($('scan-lines').value), pixels: Number($('scan-pixels').value),
    fr_hz: Number($('scan-rate').value), frames: 1}});
  window.addEventListener('pagehide', () => {
    if (P.lease) navigator.sendBeacon && fetch('/api/v1/ReleaseLease', {method: 'POST', keepalive: true,
      headers: {'Content-Type': 'application/json', 'X-Requested-With': 'nanomrac'}, body: JSON.stringify({lease_id: P.lease})});
  });
}

async function main() {
  const r = await fetch('/api/me');
  if (!r.ok) { location.href = '/login'; return; }
  P.me = await r.json();
  setText('me', String(P.me.name + ' (' + P.me.role + ')'));
  $('controls').hidden = P.me.role === 'viewer';
  $('logout').onclick = async () => {
    await fetch('/api/logout', {method: 'POST', headers: {'X-Requested-With': 'nanomrac'}});
    location.href = '/login';
  };
  $('foxglove-ticket').onclick = async () => {
    const r = await fetch('/api/foxglove-ticket', {method: 'POST', headers: {'X-Requested-With': 'nanomrac'}});
    const j = await r.json().catch(() => ({}));
    if (!r.ok) { say('Foxglove: ' + (j.code || r.status) + ': ' + (j.message || r.statusText)); return; }
    $('foxglove-url').textContent = j.url + '  (once, within ' + j.expires_in_s + ' s)';
  };
  $('window').onchange = () => { P.windowS = Number($('window').value); tellServer(); P.dirty = true; };
  P.windowS = Number($('window').value);
  $('axis').onchange = () => {
    P.axis = Number($('axis').value);
    P.env = []; P.fine = []; P.est = []; P.run = 0; P.dirty = true;
    tellServer();
    plantOf(P.axis);
  };
  try {
    const cfg = await api('GetConfig', {});
    if (cfg.design && cfg.design.fs) P.fs = Number(cfg.design.fs);
  } catch (e) { /* the loop unconfigured: the default rate */ }
  await plantOf(0);
  wireControls();
  leaseLoop();
  connect();
  // The lists and a scan's lines are asked for only while the page is seen (a tab in the
  // background costs the gateway its live frames, nothing more); at once when it is again.
  const seen = () => document.visibilityState === 'visible';
  refreshLists();
  setInterval(() => { if (seen()) refreshLists(); }, 3000);
  setInterval(() => { if (seen()) refreshScan(); }, 500);
  document.addEventListener('visibilitychange', () => {
    tellServer();
    if (seen()) { refreshLists(); refreshScan(); P.dirty = true; }
  });
  requestAnimationFrame(frame);
}

window.nanomracPanel = {
  envelopes: () => P.env.slice(),
  fine: () => P.fine.slice(),
  bin: () => P.bin,
  setWindow: (s) => { $('window').value = String(s); $('window').onchange(); },
  // ms from a sample's acquisition (its block's publication by the loop) to its plot, and from
  // an estimate's publication by the estimator: {n, p50, p99, max}
  latency: () => ({n: P.latency.length, p50: percentile(P.latency, 0.5), p99: percentile(P.latency, 0.99),
    max: P.latency.length ? Math.max(...P.latency) : null, est_p99: percentile(P.estLatency, 0.99),
    // p50 and p99 of each part: in the gateway, on the way, in the page
    parts: [0, 1, 2].map((i) => [0.5, 0.99].map((q) => percentile(P.parts.map((x) => x[i]), q)))}),
  resetLatency: () => { P.latency = []; P.parts = []; P.estLatency = []; },
  dropped: () => ({blocks: P.droppedBlocks || 0, frames: P.droppedFrames || 0}),
  estimates: () => P.est.slice(),
  plotted: () => P.plotted.map((c) => ({k0: c.k0, k1: c.k1, lo: c.lo.slice(), hi: c.hi.slice()})),
  status: () => P.status,
  run: () => P.run,
  scanLines: () => P.scan.lines.length,
  framesPerSecond: () => P.drawTimes.length,
  draws: () => P.draws,
  pending: () => P.dirty,  // something not drawn yet
  messages: () => P.messages.slice(),
  call: api,
  control,
};
main();
