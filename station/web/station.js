// The station view's page: one EventSource on /api/events, everything drawn from its events.
// Text from the station (serials, profile names, reasons) only ever goes into textContent.
'use strict';

const $ = (id) => document.getElementById(id);
const token = new URLSearchParams(location.search).get('token') || '';
const kMaxPoints = 20000;  // a unit's cloud on the page (older points thinned)
const kColors = ['#5ad1ff', '#ffb347', '#8cff66', '#ff6f91', '#c39bff', '#ffe066', '#66ffd9', '#ff9966'];

// What tests and benchmarks read: samples received, live events, their latency (ms).
const view = window.hilbenchView = {
  samples: 0, liveEvents: 0, latencies: [], latenciesNewest: [], state: 'idle', readOnly: true,
  snapshots: 0,
};
let control = null;
let status = {};
let sensors = {};  // unit -> {points: [[t,x,y,z]], samples, dropped_bytes, failure}
let step = null;
let lastT = 0;
let table = null;
let gnss = null;
let events = null;

function text(el, s) { el.textContent = s === undefined || s === null ? '' : String(s); }
function fmt(v) {
  if (typeof v !== 'number') return String(v);
  if (!isFinite(v)) return v > 0 ? '∞' : v < 0 ? '−∞' : 'NaN';
  return Number(v.toPrecision(4)).toString();
}

function log(s) {
  const li = document.createElement('li');
  text(li, new Date().toLocaleTimeString() + '  ' + s);
  const ol = $('log');
  ol.appendChild(li);
  while (ol.children.length > 200) ol.removeChild(ol.firstChild);
  ol.scrollTop = ol.scrollHeight;
}

// ---- control

function headers() {
  const h = {'Content-Type': 'application/json', 'X-Hilbench-Token': token};
  if (control) h['X-Hilbench-Control'] = control;
  return h;
}

async function post(path, body) {
  const r = await fetch(path, {method: 'POST', headers: headers(), body: JSON.stringify(body || {})});
  const j = await r.json().catch(() => ({}));
  if (!r.ok) throw new Error(j.error || (r.status + ' ' + r.statusText));
  return j;
}

async function claim() {
  if (!token) {
    view.readOnly = true;
    text($('control-state'), 'watching (read-only: open the address with ?token= to control)');
    return;
  }
  try {
    control = (await post('/api/control')).control;
    view.readOnly = false;
    text($('control-state'), 'in control');
  } catch (e) {
    control = null;
    view.readOnly = true;
    text($('control-state'), 'watching (read-only): ' + e.message);
  }
}

function updateButtons() {
  const running = status.state === 'running';
  $('start').disabled = view.readOnly || running || $('unit').value.trim() === '' || !$('profile').value;
  $('stop').disabled = view.readOnly || !running;
  $('unit').disabled = view.readOnly;
  $('profile').disabled = view.readOnly;
}

async function start() {
  if ($('start').disabled) return;
  text($('control-note'), '');
  try {
    await post('/api/start', {unit: $('unit').value.trim(), profile: $('profile').value});
  } catch (e) {
    text($('control-note'), 'not started: ' + e.message);
  }
}

async function stop() {
  try {
    await post('/api/stop');
    log('stop asked: the table stops, the run ends ABORTED with everything kept');
  } catch (e) {
    text($('control-note'), 'stop refused: ' + e.message);
  }
}

// ---- the banner, progress, tables

function showStatus(s) {
  status = s;
  view.state = s.state;
  text($('station'), s.station);
  text($('mode'), s.mode);
  const v = $('verdict');
  if (s.state === 'running') {
    v.className = 'running';
    text(v, 'RUNNING');
  } else if (s.state === 'done') {
    v.className = s.verdict;
    text(v, s.verdict);
  } else {
    v.className = 'idle';
    text(v, 'READY');
  }
  text($('banner-unit'), s.unit ? 'unit ' + s.unit + (s.profile ? ' · profile ' + s.profile : '') : '');
  text($('reason'), s.state === 'done' ? s.reason : '');
  const a = $('report');
  if (s.state === 'done' && s.report) {
    a.href = s.report;
    a.hidden = false;
  } else {
    a.hidden = true;
    a.removeAttribute('href');
  }
  updateButtons();
}

function showProgress() {
  if (!step) {
    text($('progress-text'), status.state === 'running' ? (status.stage || 'starting') : 'no run yet');
    $('bar-fill').style.width = '0';
    return;
  }
  const whole = status.state === 'done' && (status.verdict === 'PASS' || status.verdict === 'MARGINAL' ||
                                            status.verdict === 'FAIL');
  const frac = whole ? 1 : Math.min(1, Math.max(lastT, step.t_s) / step.total_s);
  $('bar-fill').style.width = (100 * frac).toFixed(1) + '%';
  let s = 'step ' + step.index + '/' + step.count + ' ' + step.label;
  if (status.state === 'running' && step.left_wall_s !== null) s += ' · ~' + step.left_wall_s + ' s left';
  if (status.state === 'done') s += whole ? ' · finished' : ' · stopped';
  text($('progress-text'), s);
}

function showTable() {
  if (!table) return;
  ['roll', 'pitch', 'yaw'].forEach((n, i) => text($(n), table.deg[i].toFixed(2)));
}

function showSensors() {
  const tb = $('sensors').tBodies[0];
  tb.replaceChildren();
  Object.keys(sensors).forEach((unit, k) => {
    const s = sensors[unit];
    const tr = tb.insertRow();
    const c0 = tr.insertCell();
    c0.style.color = kColors[k % kColors.length];
    text(c0, unit);
    text(tr.insertCell(), s.samples);
    const pts = s.points;
    const span = pts.length > 1 ? pts[pts.length - 1][0] - pts[0][0] : 0;
    text(tr.insertCell(), span > 0 ? (s.samples / span).toFixed(1) + ' Hz' : '–');
    text(tr.insertCell(), s.dropped_bytes);
    text(tr.insertCell(), s.failure ? 'stopped: ' + s.failure : status.state === 'running' ? 'sending' : 'run over');
  });
  if (gnss) {
    const tr = tb.insertRow();
    text(tr.insertCell(), 'GNSS receiver');
    text(tr.insertCell(), gnss.fixes + ' fixes (' + gnss.valid + ' valid)');
    const span = (gnss.t_s || 0) - (gnss.t0_s || 0);
    text(tr.insertCell(), span > 0 ? ((gnss.fixes - 1) / span).toFixed(2) + ' Hz' : '–');
    text(tr.insertCell(), '–');
    text(tr.insertCell(), gnss.sats !== undefined
      ? gnss.sats + ' satellites, ' + gnss.lat_deg.toFixed(5) + '°, ' + gnss.lon_deg.toFixed(5) + '°'
      : 'no fix yet');
  }
}

function addMeasurement(m) {
  const tr = $('measurements').tBodies[0].insertRow();
  text(tr.insertCell(), m.serial);
  const name = tr.insertCell();
  text(name, m.name);
  if (m.description) name.title = m.description;
  text(tr.insertCell(), fmt(m.value) + ' ' + (m.unit || ''));
  text(tr.insertCell(), m.limit || '');
  text(tr.insertCell(), m.margin === undefined ? '' : fmt(m.margin));
  const o = tr.insertCell();
  o.className = m.outcome;
  text(o, m.outcome);
}

async function showRuns() {
  try {
    const runs = await (await fetch('/api/runs')).json();
    const tb = $('runs').tBodies[0];
    tb.replaceChildren();
    for (const r of runs) {
      const tr = tb.insertRow();
      text(tr.insertCell(), r.start_utc);
      text(tr.insertCell(), r.unit);
      text(tr.insertCell(), r.profile);
      const o = tr.insertCell();
      o.className = r.outcome;
      text(o, r.outcome);
      const c = tr.insertCell();
      if (r.report) {
        const a = document.createElement('a');
        a.href = r.report;
        text(a, 'report');
        c.appendChild(a);
      }
    }
  } catch (e) { /* the list is a convenience: the run's own banner has its link */ }
}

// ---- the live plots

function addPoints(unit, pts) {
  const s = sensors[unit] || (sensors[unit] = {points: [], samples: 0, dropped_bytes: 0, failure: ''});
  for (const p of pts) s.points.push(p);
  if (s.points.length > kMaxPoints) s.points = s.points.filter((_, i) => i % 2 === 0);
  if (pts.length) lastT = Math.max(lastT, pts[pts.length - 1][0]);
  view.samples += pts.length;
  return s;
}

function centre(pts) {
  const lo = [Infinity, Infinity, Infinity], hi = [-Infinity, -Infinity, -Infinity];
  for (const p of pts)
    for (let a = 0; a < 3; ++a) { lo[a] = Math.min(lo[a], p[a + 1]); hi[a] = Math.max(hi[a], p[a + 1]); }
  const c = [0, 1, 2].map((a) => (lo[a] + hi[a]) / 2);
  const r = Math.max(1e-6, ...[0, 1, 2].map((a) => (hi[a] - lo[a]) / 2));
  return {c, r};
}

let angle = 0;
function drawCloud() {
  const cv = $('cloud'), g = cv.getContext('2d');
  g.clearRect(0, 0, cv.width, cv.height);
  const w = cv.width, half = w / 2, tilt = 0.35;
  const ca = Math.cos(angle), sa = Math.sin(angle), ct = Math.cos(tilt), st = Math.sin(tilt);
  Object.keys(sensors).forEach((unit, k) => {
    const pts = sensors[unit].points;
    if (!pts.length) return;
    const {c, r} = centre(pts);
    g.fillStyle = kColors[k % kColors.length];
    for (const p of pts) {
      const x = (p[1] - c[0]) / r, y = (p[2] - c[1]) / r, z = (p[3] - c[2]) / r;
      const xr = ca * x - sa * y, yr = sa * x + ca * y;  // turn about z, then tilt towards the viewer
      const yv = ct * z - st * yr;
      g.fillRect(half + 0.42 * w * xr - 1, half - 0.42 * w * yv - 1, 2, 2);
    }
  });
}

// The 48 cells of cal_sphere_coverage (analysis/src/calibration.cpp): bands of equal height in z
// have equal area, so this 8 x 6 grid is an equal-area map of the sphere.
function drawCoverage() {
  const cv = $('coverage'), g = cv.getContext('2d');
  g.clearRect(0, 0, cv.width, cv.height);
  const units = Object.keys(sensors);
  const hit = new Array(48).fill(false);
  if (units.length) {
    const pts = sensors[units[0]].points;
    const {c} = centre(pts);
    for (const p of pts) {
      const x = p[1] - c[0], y = p[2] - c[1], z = p[3] - c[2], n = Math.hypot(x, y, z);
      if (!(n > 0)) continue;
      const band = Math.min(5, Math.max(0, Math.floor((z / n + 1) / 2 * 6)));
      const sector = Math.min(7, Math.max(0, Math.floor((Math.atan2(y, x) + Math.PI) / (2 * Math.PI) * 8)));
      hit[band * 8 + sector] = true;
    }
  }
  const cw = cv.width / 8, ch = cv.height / 6;
  let n = 0;
  for (let band = 0; band < 6; ++band)
    for (let sector = 0; sector < 8; ++sector) {
      const on = hit[band * 8 + sector];
      n += on;
      g.fillStyle = on ? '#1b7f3b' : '#2a3142';
      g.fillRect(sector * cw + 2, (5 - band) * ch + 2, cw - 4, ch - 4);
    }
  text($('coverage-text'), 'Sphere coverage' + (units.length ? ' of ' + units[0] : '') + ': ' + n +
       '/48 cells (' + Math.round(100 * n / 48) + ' %), empty cells dark; z bands (top: +z) × 8 azimuth sectors');
}

function drawNorm() {
  const cv = $('bnorm'), g = cv.getContext('2d');
  g.clearRect(0, 0, cv.width, cv.height);
  const t1 = lastT, t0 = t1 - 60;
  let lo = Infinity, hi = -Infinity;
  const series = Object.keys(sensors).map((unit) => {
    const s = [];
    for (const p of sensors[unit].points) {
      if (p[0] < t0) continue;
      const b = Math.hypot(p[1], p[2], p[3]);
      s.push([p[0], b]);
      lo = Math.min(lo, b);
      hi = Math.max(hi, b);
    }
    return s;
  });
  if (!(hi > lo)) { hi = lo + 1e-3; }
  const pad = 0.1 * (hi - lo);
  lo -= pad; hi += pad;
  g.fillStyle = '#aab';
  g.font = '11px DejaVu Sans';
  g.fillText(isFinite(hi) ? hi.toFixed(3) : '', 4, 12);
  g.fillText(isFinite(lo) ? lo.toFixed(3) : '', 4, cv.height - 4);
  series.forEach((s, k) => {
    g.strokeStyle = kColors[k % kColors.length];
    g.beginPath();
    s.forEach(([t, b], i) => {
      const x = (t - t0) / 60 * cv.width, y = cv.height - (b - lo) / (hi - lo) * cv.height;
      if (i === 0) g.moveTo(x, y); else g.lineTo(x, y);
    });
    g.stroke();
  });
}

let dirty = true;
function frame() {
  angle += 0.01;
  drawCloud();
  if (dirty) {
    drawCoverage();
    drawNorm();
    showSensors();
    showProgress();
    showTable();
    dirty = false;
  }
}

// ---- events

function onSnapshot(d) {
  view.snapshots++;
  sensors = {};
  lastT = 0;
  for (const [unit, s] of Object.entries(d.sensors || {})) {
    addPoints(unit, s.points);
    Object.assign(sensors[unit], {samples: s.samples, dropped_bytes: s.dropped_bytes, failure: s.failure});
  }
  step = d.step;
  table = d.table || null;
  gnss = d.gnss || null;
  $('measurements').tBodies[0].replaceChildren();
  for (const m of d.measurements || []) addMeasurement(m);
  showStatus(d.status);
  if (d.question) ask(d.question);
  dirty = true;
}

function ask(question) {
  const dlg = $('confirm');
  if (question === null) { if (dlg.open) dlg.close(); return; }
  if (view.readOnly) { log('waiting for the operator to confirm motion'); return; }
  text($('confirm-text'), question);
  if (!dlg.open) dlg.showModal();
}

function connect() {
  events = new EventSource('/api/events' + (control ? '?control=' + encodeURIComponent(control) : ''));
  events.addEventListener('snapshot', (e) => onSnapshot(JSON.parse(e.data)));
  events.addEventListener('run', (e) => {
    sensors = {};
    step = null;
    lastT = 0;
    table = null;
    gnss = null;
    $('measurements').tBodies[0].replaceChildren();
    showStatus(JSON.parse(e.data));
    log('run started');
    dirty = true;
  });
  events.addEventListener('live', (e) => {
    const d = JSON.parse(e.data);
    view.liveEvents++;
    if (d.rx_first_wall_ms) {
      // The oldest sample's age (its wait for the next flush, every 25 ms, included), and the newest's.
      const now = Date.now();
      view.latencies.push(now - d.rx_first_wall_ms);
      view.latenciesNewest.push(now - d.rx_last_wall_ms);
      if (view.latencies.length > 5000) view.latencies.shift(), view.latenciesNewest.shift();
    }
    if (d.table) table = d.table;
    if (d.gnss) gnss = d.gnss;
    for (const [unit, s] of Object.entries(d.sensors || {})) {
      const u = addPoints(unit, s.points);
      u.samples = s.samples;
      u.dropped_bytes = s.dropped_bytes;
    }
    dirty = true;
  });
  events.addEventListener('step', (e) => { step = JSON.parse(e.data); dirty = true; });
  events.addEventListener('stage', (e) => { status.stage = JSON.parse(e.data).stage; dirty = true; });
  events.addEventListener('line', (e) => log(JSON.parse(e.data).text));
  events.addEventListener('unit_failed', (e) => {
    const d = JSON.parse(e.data);
    if (sensors[d.unit]) sensors[d.unit].failure = d.why;
    log('unit ' + d.unit + ' stopped: ' + d.why);
    dirty = true;
  });
  events.addEventListener('measurement', (e) => addMeasurement(JSON.parse(e.data)));
  events.addEventListener('unit_verdict', (e) => {
    const d = JSON.parse(e.data);
    log('unit ' + d.unit + ': ' + d.verdict + (d.reason ? ' - ' + d.reason : ''));
  });
  events.addEventListener('verdict', (e) => {
    showStatus(JSON.parse(e.data));
    log('verdict: ' + status.verdict + (status.reason ? ' - ' + status.reason : ''));
    dirty = true;
    showRuns();
  });
  events.addEventListener('confirm', (e) => ask(JSON.parse(e.data).question));
  events.onerror = () => {
    // The station went away or restarted: try again, taking control again if this page had it.
    text($('control-state'), 'connection lost, retrying…');
    events.close();
    setTimeout(async () => { await claim(); connect(); }, 1000);
  };
}

async function init() {
  const profiles = await (await fetch('/api/profiles')).json();
  for (const p of profiles) {
    const o = document.createElement('option');
    o.value = p.id;
    text(o, p.id + ' (' + Math.round(p.duration_s) + ' s)');
    o.title = p.description || '';
    $('profile').appendChild(o);
  }
  const keep = profiles.find((p) => p.id === 'acceptance');
  if (keep) $('profile').value = 'acceptance';
  await claim();
  connect();
  showRuns();
  $('unit').addEventListener('input', updateButtons);
  // A barcode scanner types the serial and Enter: Enter starts.
  $('unit').addEventListener('keydown', (e) => { if (e.key === 'Enter') { e.preventDefault(); start(); } });
  $('profile').addEventListener('change', updateButtons);
  $('start').addEventListener('click', start);
  $('stop').addEventListener('click', stop);
  $('confirm-yes').addEventListener('click', () => { $('confirm').close(); post('/api/confirm', {yes: true}); });
  $('confirm-no').addEventListener('click', () => { $('confirm').close(); post('/api/confirm', {yes: false}); });
  setInterval(frame, 50);
}

init();
