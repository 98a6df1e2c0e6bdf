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
let profiles = [];  // from /api/profiles: id, name, duration_s, steps [{kind, label, duration_s}]
let units = {};     // serial -> {slot, port, verdict, reason}
let measurements = [];
let steps = [];     // the running profile's: {kind, label, duration_s, state, t0_s, took_s}
const kProfileKey = 'hilbench.profile';  // the last profile used, per browser
const kControlKey = 'hilbench.control';  // this tab's control lease, kept across a reload
const kResidualGatePct = 1.5;  // the residual gate's default (analysis QualityLimits)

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
    // A reload in this tab takes back the control it had (the station checks it is still that).
    try { control = control || sessionStorage.getItem(kControlKey); } catch (e) { /* none */ }
    control = (await post('/api/control')).control;
    try { sessionStorage.setItem(kControlKey, control); } catch (e) { /* none */ }
    view.readOnly = false;
    text($('control-state'), 'in control');
  } catch (e) {
    try { sessionStorage.removeItem(kControlKey); } catch (e2) { /* none */ }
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
  // Locked, not disabled, while a run is on: it keeps the focus, so a scan then is refused with a
  // word (keydown below) and never appended to the serial of the run.
  $('unit').readOnly = running;
  $('profile').disabled = view.readOnly || running;
}

// The next unit's scan: the field emptied and focused at each verdict, so a scanner's keys go
// there with no click.
function readyForNextScan() {
  const u = $('unit');
  u.value = '';
  updateButtons();
  if (!view.readOnly) {
    u.focus();
    u.select();
  }
}

function refuseScan() {
  text($('control-note'), 'a run is on: that scan was not taken. Scan the next unit after the verdict.');
}

async function start() {
  if ($('start').disabled) return;
  text($('control-note'), '');
  try {
    try { localStorage.setItem(kProfileKey, $('profile').value); } catch (e) { /* private mode */ }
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
  // At once, not at the next frame: a new run's RUNNING never stands beside the last run's steps.
  showProgress();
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
  Object.keys(sensors).forEach((unit) => {
    const s = sensors[unit], k = Math.max(0, orderedUnits().indexOf(unit));
    const tr = tb.insertRow();
    const c0 = tr.insertCell();
    c0.style.color = kColors[k % kColors.length];
    text(c0, unit);
    text(tr.insertCell(), s.samples);
    text(tr.insertCell(), rateText(s));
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
  measurements.push(m);
  if (!units[m.serial]) addUnit({serial: m.serial});
  measurementsDirty = true;
}

// Grouped per unit (slot order): what a limit judged first, then the calibration's gates, then
// what is only reported.
let measurementsDirty = false;
function rank(m) {
  if (m.gate) return 1;
  return m.outcome === 'UNCHECKED' || !m.outcome ? 2 : 0;
}
function showMeasurements() {
  measurementsDirty = false;
  const tb = $('measurements').tBodies[0];
  tb.replaceChildren();
  const serials = orderedUnits();
  for (const serial of serials) {
    const mine = measurements.filter((m) => m.serial === serial);
    if (!mine.length) continue;
    mine.sort((a, b) => rank(a) - rank(b));
    if (serials.length > 1) {
      const h = tb.insertRow();
      h.className = 'unit-head';
      const c = h.insertCell();
      c.colSpan = 6;
      const u = units[serial];
      text(c, 'unit ' + serial + (u && u.slot ? ' (slot ' + u.slot + ')' : '') + (u && u.verdict ? ': ' + u.verdict : ''));
    }
    for (const m of mine) {
      const tr = tb.insertRow();
      if (m.gate) tr.className = 'gate';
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
  }
}

// ---- the units' tiles

function orderedUnits() {
  return Object.keys(units).sort((a, b) => (units[a].slot || 99) - (units[b].slot || 99));
}

function addUnit(u) {
  const had = units[u.serial];
  units[u.serial] = Object.assign(had || {verdict: null, reason: ''}, u);
  if (!had) unitsChanged = true;
  dirty = true;
}
let unitsChanged = true;

function tile(serial) {
  let el = document.querySelector('#units .unit[data-serial="' + CSS.escape(serial) + '"]');
  if (el) return el;
  el = document.createElement('div');
  el.className = 'unit';
  el.dataset.serial = serial;
  for (const part of ['slot', 'serial', 'verdict', 'reason', 'quality']) {
    const d = document.createElement('div');
    d.className = part;
    el.appendChild(d);
  }
  $('units').appendChild(el);
  return el;
}

function showUnits() {
  if (unitsChanged) {
    $('units').replaceChildren();
    unitsChanged = false;
  }
  orderedUnits().forEach((serial, k) => {
    const u = units[serial], el = tile(serial), s = sensors[serial];
    el.querySelector('.slot').style.color = kColors[k % kColors.length];
    text(el.querySelector('.slot'), (u.slot ? 'slot ' + u.slot : 'unit') + (u.port ? ' · ' + u.port : ''));
    text(el.querySelector('.serial'), serial);
    const v = el.querySelector('.verdict');
    const word = u.verdict || (status.state === 'running' ? 'RUNNING' : status.state === 'done' ? status.verdict : '');
    v.className = 'verdict ' + (u.verdict || (status.state === 'running' ? 'running' : status.verdict || ''));
    text(v, word || '');
    el.className = 'unit' + (u.verdict ? ' ' + u.verdict : '');
    text(el.querySelector('.reason'), u.verdict ? u.reason : s && s.failure ? 'stopped: ' + s.failure : '');
    const q = el.querySelector('.quality');
    q.replaceChildren();
    const f = s ? s.quality : null;
    const rows = [['rate', s ? rateText(s) : '–'],
                  ['coverage', f ? f.cells + '/48 cells' : '–'],
                  ['gaps', f ? f.gaps_pct.toFixed(0) + ' %' : '–'],
                  ['variance', f ? f.variance_pct.toFixed(2) + ' %' : '–'],
                  ['wobble', f ? f.wobble_pct.toFixed(2) + ' %' : '–'],
                  ['fit error', f ? f.fit_error_pct.toFixed(2) + ' %' : '–']];
    for (const [k2, val] of rows) {
      const b = document.createElement('b');
      text(b, k2);
      const span = document.createElement('span');
      text(span, val);
      q.append(b, span);
    }
  });
}

function rateText(s) {
  const pts = s.points;
  const span = pts.length > 1 ? pts[pts.length - 1][0] - pts[0][0] : 0;
  return span > 0 ? (s.samples / span).toFixed(1) + ' Hz' : '–';
}

// MotionCal's live figures, from the samples so far about a fitted sphere (hard iron only: the
// run's own fits come after the motion): gaps, the share of the 48 equal-area cells still empty;
// variance, the spread of |B| as sent, % of its mean; wobble, how far the centre fitted on the
// first half of the samples lies from the second half's, % of the radius; fit error, the RMS of
// |B - centre| - radius, % of the radius.
function sphereFit(pts, i0, i1) {
  if (i1 - i0 < 10) return null;
  let mx = 0, my = 0, mz = 0;
  for (let i = i0; i < i1; ++i) { mx += pts[i][1]; my += pts[i][2]; mz += pts[i][3]; }
  const n = i1 - i0;
  mx /= n; my /= n; mz /= n;
  // |p|^2 = 2 c.p + k about the mean (conditioning): normal equations of [2x 2y 2z 1].
  const A = [[0, 0, 0, 0], [0, 0, 0, 0], [0, 0, 0, 0], [0, 0, 0, 0]], b = [0, 0, 0, 0];
  for (let i = i0; i < i1; ++i) {
    const r = [2 * (pts[i][1] - mx), 2 * (pts[i][2] - my), 2 * (pts[i][3] - mz), 1];
    const y = (pts[i][1] - mx) ** 2 + (pts[i][2] - my) ** 2 + (pts[i][3] - mz) ** 2;
    for (let a = 0; a < 4; ++a) {
      b[a] += r[a] * y;
      for (let c = 0; c < 4; ++c) A[a][c] += r[a] * r[c];
    }
  }
  for (let c = 0; c < 4; ++c) {  // Gauss-Jordan with partial pivoting
    let p = c;
    for (let r2 = c + 1; r2 < 4; ++r2) if (Math.abs(A[r2][c]) > Math.abs(A[p][c])) p = r2;
    if (!(Math.abs(A[p][c]) > 1e-300)) return null;
    [A[c], A[p]] = [A[p], A[c]];
    [b[c], b[p]] = [b[p], b[c]];
    for (let r2 = 0; r2 < 4; ++r2) {
      if (r2 === c) continue;
      const f = A[r2][c] / A[c][c];
      for (let k = c; k < 4; ++k) A[r2][k] -= f * A[c][k];
      b[r2] -= f * b[c];
    }
  }
  const c = [b[0] / A[0][0], b[1] / A[1][1], b[2] / A[2][2]], k = b[3] / A[3][3];
  const r = Math.sqrt(k + c[0] * c[0] + c[1] * c[1] + c[2] * c[2]);
  if (!(r > 0)) return null;
  return {c: [c[0] + mx, c[1] + my, c[2] + mz], r};
}

function quality(s) {
  const pts = s.points, n = pts.length;
  const fit = sphereFit(pts, 0, n);
  if (!fit) return null;
  const hit = new Array(48).fill(false);
  let ss = 0, sb = 0, sb2 = 0;
  for (const p of pts) {
    const x = p[1] - fit.c[0], y = p[2] - fit.c[1], z = p[3] - fit.c[2], d = Math.hypot(x, y, z);
    ss += (d - fit.r) ** 2;
    const b = Math.hypot(p[1], p[2], p[3]);
    sb += b; sb2 += b * b;
    const cell = sphereCell(x, y, z);
    if (cell >= 0) hit[cell] = true;
  }
  const cells = hit.filter(Boolean).length, mean = sb / n;
  const h1 = sphereFit(pts, 0, n >> 1), h2 = sphereFit(pts, n >> 1, n);
  const wobble = h1 && h2 ? Math.hypot(h1.c[0] - h2.c[0], h1.c[1] - h2.c[1], h1.c[2] - h2.c[2]) : NaN;
  return {fit, hit, cells, gaps_pct: 100 * (48 - cells) / 48,
          variance_pct: 100 * Math.sqrt(Math.max(0, sb2 / n - mean * mean)) / mean,
          wobble_pct: 100 * wobble / fit.r, fit_error_pct: 100 * Math.sqrt(ss / n) / fit.r};
}

// The cell of cal_sphere_coverage (analysis/src/calibration.cpp): 6 bands of equal height in z
// (equal area) x 8 azimuth sectors from -180 deg.
function sphereCell(x, y, z) {
  const n = Math.hypot(x, y, z);
  if (!(n > 0)) return -1;
  const band = Math.min(5, Math.max(0, Math.floor((z / n + 1) / 2 * 6)));
  const sector = Math.min(7, Math.max(0, Math.floor((Math.atan2(y, x) + Math.PI) / (2 * Math.PI) * 8)));
  return band * 8 + sector;
}

// ---- the profile's steps

function stepsOf(profileId) {
  const p = profiles.find((q) => q.id === profileId);
  return p && p.steps ? p.steps.map((st) => Object.assign({state: 'pending', t0_s: null, took_s: null}, st)) : [];
}

function onStep(d) {
  if (!steps.length || steps.length !== d.count) steps = stepsOf(status.profile);
  const i = d.index - 1;
  steps.forEach((st, k) => { if (k < i) st.state = 'done'; });
  if (i > 0 && steps[i - 1] && steps[i - 1].t0_s !== null) steps[i - 1].took_s = d.t_s - steps[i - 1].t0_s;
  if (steps[i]) {
    steps[i].state = 'running';
    steps[i].t0_s = d.t_s;
  }
}

function finishSteps(whole) {
  for (const st of steps) {
    if (st.state !== 'running') continue;
    st.state = 'done';
    st.stopped = !whole;
    if (st.t0_s !== null) st.took_s = Math.max(0, lastT - st.t0_s);
  }
}

function showSteps() {
  const ol = $('steps');
  if (ol.children.length !== steps.length) {
    ol.replaceChildren();
    for (let k = 0; k < steps.length; ++k) {
      const li = document.createElement('li');
      const kind = document.createElement('span');
      kind.className = 'kind';
      const label = document.createElement('span');
      label.className = 'label';
      const dur = document.createElement('span');
      dur.className = 'dur';
      li.append(kind, label, dur);
      ol.appendChild(li);
    }
  }
  steps.forEach((st, k) => {
    const li = ol.children[k];
    li.dataset.state = st.state;
    text(li.querySelector('.kind'), st.kind);
    text(li.querySelector('.label'), st.label + (st.stopped ? ' (stopped)' : ''));
    text(li.querySelector('.dur'), st.took_s !== null ? st.took_s.toFixed(1) + ' s'
      : st.state === 'running' ? 'running' : '~' + st.duration_s.toFixed(st.duration_s < 10 ? 1 : 0) + ' s');
    if (st.state === 'running' && li.scrollIntoView && ol.scrollHeight > ol.clientHeight) {
      ol.scrollTop = Math.max(0, li.offsetTop - ol.offsetTop - ol.clientHeight / 3);
    }
  });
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
  const s = sensors[unit] || (sensors[unit] = {points: [], samples: 0, dropped_bytes: 0, failure: '', quality: null});
  if (!units[unit]) addUnit({serial: unit});
  for (const p of pts) s.points.push(p);
  if (s.points.length > kMaxPoints) s.points = s.points.filter((_, i) => i % 2 === 0);
  if (pts.length) lastT = Math.max(lastT, pts[pts.length - 1][0]);
  view.samples += pts.length;
  return s;
}

let angle = 0;
// Each unit's cloud about its live sphere fit's centre, scaled by its radius: the wire sphere
// (equator and two meridians) is that radius, the axes are the sensor's, each 1.3 radii long.
function drawCloud() {
  const cv = $('cloud'), g = cv.getContext('2d');
  g.clearRect(0, 0, cv.width, cv.height);
  const w = cv.width, half = w / 2, scale = 0.36 * w, tilt = 0.35;
  const ca = Math.cos(angle), sa = Math.sin(angle), ct = Math.cos(tilt), st = Math.sin(tilt);
  const project = (x, y, z) => {
    const xr = ca * x - sa * y, yr = sa * x + ca * y;  // turn about z, then tilt towards the viewer
    return [half + scale * xr, half - scale * (ct * z - st * yr)];
  };
  // The points straight into the pixels (a fillRect each cost 27 ms a frame for 45k points in
  // headless Chromium; this a few), then the lines drawn over them.
  const img = g.getImageData(0, 0, cv.width, cv.height), px = img.data, W = cv.width, Hh = cv.height;
  Object.keys(sensors).forEach((unit) => {
    const s = sensors[unit], pts = s.points, q = s.quality;
    if (!pts.length || !q) return;
    const k = orderedUnits().indexOf(unit), hex = kColors[(k < 0 ? 0 : k) % kColors.length];
    const cr = parseInt(hex.slice(1, 3), 16), cg = parseInt(hex.slice(3, 5), 16), cb = parseInt(hex.slice(5, 7), 16);
    const {c} = q.fit, r = expectedField() || q.fit.r;
    for (const p of pts) {
      const x = (p[1] - c[0]) / r, y = (p[2] - c[1]) / r, z = (p[3] - c[2]) / r;
      const xr = ca * x - sa * y, yr = sa * x + ca * y;
      const X = Math.round(half + scale * xr), Y = Math.round(half - scale * (ct * z - st * yr));
      if (X < 0 || Y < 0 || X >= W - 1 || Y >= Hh - 1) continue;
      for (const o of [4 * (Y * W + X), 4 * (Y * W + X + 1), 4 * ((Y + 1) * W + X), 4 * ((Y + 1) * W + X + 1)]) {
        px[o] = cr; px[o + 1] = cg; px[o + 2] = cb; px[o + 3] = 255;
      }
    }
  });
  g.putImageData(img, 0, 0);
  g.strokeStyle = 'rgba(200, 210, 230, 0.35)';
  g.lineWidth = 1;
  for (const circle of [(t) => [Math.cos(t), Math.sin(t), 0], (t) => [Math.cos(t), 0, Math.sin(t)],
                        (t) => [0, Math.cos(t), Math.sin(t)]]) {
    g.beginPath();
    for (let k = 0; k <= 72; ++k) {
      const [x, y] = project(...circle(k / 72 * 2 * Math.PI));
      if (k === 0) g.moveTo(x, y); else g.lineTo(x, y);
    }
    g.stroke();
  }
  const [ox, oy] = project(0, 0, 0);
  g.font = '13px DejaVu Sans';
  [['x', [1.3, 0, 0], '#ff5a5a'], ['y', [0, 1.3, 0], '#5adb6a'], ['z', [0, 0, 1.3], '#6aa8ff']].forEach(
    ([name, v, colour]) => {
      const [x, y] = project(...v);
      g.strokeStyle = colour;
      g.fillStyle = colour;
      g.lineWidth = 2;
      g.beginPath();
      g.moveTo(ox, oy);
      g.lineTo(x, y);
      g.stroke();
      g.fillText(name, x + 3, y - 3);
    });
  const first = orderedUnits().map((u) => sensors[u]).find((s) => s && s.quality);
  g.fillStyle = '#aab';
  const expected = expectedField();
  g.fillText(!first ? 'no samples yet'
             : expected ? 'sphere: expected |B| = ' + expected.toFixed(3) + ' G (WMM at the fix); fitted r = ' +
                          first.quality.fit.r.toFixed(3) + ' G'
             : 'sphere: fitted r = ' + first.quality.fit.r.toFixed(3) + ' G (no fix yet)' +
               (Object.keys(sensors).length > 1 ? ', each unit on its own' : ''), 8, w - 10);
}

// The field's magnitude at the receiver's first fix (the station's WMM), gauss; null before.
function expectedField() {
  return gnss && gnss.field_gauss > 0 ? gnss.field_gauss : null;
}

// One 8 x 6 grid per unit (small multiples), cells as cal_sphere_coverage's.
function drawCoverage() {
  const cv = $('coverage'), g = cv.getContext('2d');
  g.clearRect(0, 0, cv.width, cv.height);
  const list = orderedUnits().filter((u) => sensors[u]);
  const n = Math.max(1, list.length), cols = Math.min(n, 2), rows = Math.ceil(n / cols);
  const gw = cv.width / cols, gh = cv.height / rows;
  g.font = '11px DejaVu Sans';
  const parts = [];
  list.forEach((unit, k) => {
    const q = sensors[unit].quality, x0 = (k % cols) * gw, y0 = Math.floor(k / cols) * gh;
    const head = n > 1 ? 14 : 0, cw = (gw - 6) / 8, ch = (gh - head - 4) / 6;
    if (n > 1) {
      g.fillStyle = kColors[k % kColors.length];
      g.fillText(unit + (q ? ': ' + q.cells + '/48' : ''), x0 + 3, y0 + 11);
    }
    for (let band = 0; band < 6; ++band)
      for (let sector = 0; sector < 8; ++sector) {
        const on = q && q.hit[band * 8 + sector];
        g.fillStyle = on ? '#1b7f3b' : '#2a3142';
        g.fillRect(x0 + 3 + sector * cw + 1, y0 + head + (5 - band) * ch + 1, cw - 2, ch - 2);
      }
    if (q) parts.push(unit + ' ' + q.cells + '/48 (' + Math.round(100 * q.cells / 48) + ' %)');
  });
  text($('coverage-text'), 'Sphere coverage, 48 equal-area cells (z bands, top +z, × 8 azimuth sectors; empty cells dark): ' +
       (parts.length ? parts.join(', ') : 'no samples yet'));
}

// |B - centre| against time with a time axis, and the residual gate's band about the fitted radius.
function drawNorm() {
  const cv = $('bnorm'), g = cv.getContext('2d');
  g.clearRect(0, 0, cv.width, cv.height);
  const left = 48, bottom = 20, W = cv.width - left - 6, H = cv.height - bottom - 6;
  const t1 = Math.max(lastT, 60), t0 = t1 - 60;
  const list = orderedUnits().filter((u) => sensors[u] && sensors[u].quality);
  let lo = Infinity, hi = -Infinity;
  const series = list.map((unit) => {
    const {c} = sensors[unit].quality.fit, out = [];
    for (const p of sensors[unit].points) {
      if (p[0] < t0) continue;
      const b = Math.hypot(p[1] - c[0], p[2] - c[1], p[3] - c[2]);
      out.push([p[0], b]);
      lo = Math.min(lo, b);
      hi = Math.max(hi, b);
    }
    return out;
  });
  const first = list.length ? sensors[list[0]].quality.fit.r : null, expected = expectedField();
  if (first) {
    lo = Math.min(lo, first * (1 - 2 * kResidualGatePct / 100));
    hi = Math.max(hi, first * (1 + 2 * kResidualGatePct / 100));
  }
  if (expected && first) lo = Math.min(lo, expected * 0.99), hi = Math.max(hi, expected * 1.01);
  if (!(hi > lo)) { lo = 0; hi = 1; }
  const X = (t) => left + (t - t0) / 60 * W, Y = (b) => 6 + H - (b - lo) / (hi - lo) * H;
  if (first) {  // the gate band first, so the samples stay visible on it
    g.fillStyle = 'rgba(27, 127, 59, 0.35)';
    const yTop = Y(first * (1 + kResidualGatePct / 100)), yBot = Y(first * (1 - kResidualGatePct / 100));
    g.fillRect(left, yTop, W, yBot - yTop);
  }
  g.strokeStyle = '#556';
  g.fillStyle = '#aab';
  g.font = '11px DejaVu Sans';
  g.beginPath();
  g.moveTo(left, 6); g.lineTo(left, 6 + H); g.lineTo(left + W, 6 + H);
  g.stroke();
  for (let k = 0; k <= 3; ++k) {
    const b = lo + (hi - lo) * k / 3;
    g.fillText(b.toFixed(3), 2, Y(b) + 4);
  }
  for (let t = Math.ceil(t0 / 10) * 10; t <= t1; t += 10) {
    g.fillText(t.toFixed(0), X(t) - 6, cv.height - 5);
    g.beginPath(); g.moveTo(X(t), 6 + H); g.lineTo(X(t), 6 + H + 4); g.stroke();
  }
  g.fillText('t (s)', left + W - 26, cv.height - 5);
  if (expected && first) {  // the expected field, dashed
    g.strokeStyle = '#ffb347';
    g.setLineDash([6, 4]);
    g.beginPath(); g.moveTo(left, Y(expected)); g.lineTo(left + W, Y(expected)); g.stroke();
    g.setLineDash([]);
  }
  series.forEach((sr, k) => {
    g.strokeStyle = kColors[k % kColors.length];
    g.beginPath();
    sr.forEach(([t, b], i) => { if (i === 0) g.moveTo(X(t), Y(b)); else g.lineTo(X(t), Y(b)); });
    g.stroke();
  });
}

let dirty = true;
function frame() {
  angle += 0.01;
  if (dirty) {
    for (const s of Object.values(sensors)) s.quality = quality(s);
    drawCoverage();
    drawNorm();
    showSensors();
    showUnits();
    showSteps();
    showProgress();
    showTable();
    dirty = false;
  }
  if (measurementsDirty) showMeasurements();
  drawCloud();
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
  status = d.status;
  units = {};
  unitsChanged = true;
  for (const u of d.units || []) addUnit(u);
  measurements = [];
  for (const m of d.measurements || []) addMeasurement(m);
  measurementsDirty = true;
  steps = stepsOf(d.status.profile);
  if (step) onStep(step);
  if (d.status.state === 'done') finishSteps(wholeRun(d.status.verdict));
  showStatus(d.status);
  if (d.question) ask(d.question);
  dirty = true;
}

function wholeRun(verdict) {
  return verdict === 'PASS' || verdict === 'MARGINAL' || verdict === 'FAIL';
}

function ask(question) {
  const dlg = $('confirm');
  if (question === null) { if (dlg.open) dlg.close(); return; }
  if (view.readOnly) { log('waiting for the operator to confirm motion'); return; }
  text($('confirm-text'), question);
  if (!dlg.open) dlg.showModal();
}

function connect() {
  events = new EventSource('/api/events' + (control ? '?control=' + encodeURIComponent(control) +
                                              '&token=' + encodeURIComponent(token) : ''));
  events.addEventListener('snapshot', (e) => onSnapshot(JSON.parse(e.data)));
  events.addEventListener('run', (e) => {
    sensors = {};
    step = null;
    lastT = 0;
    table = null;
    gnss = null;
    units = {};
    unitsChanged = true;
    measurements = [];
    measurementsDirty = true;
    const st = JSON.parse(e.data);
    steps = stepsOf(st.profile);
    showStatus(st);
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
  events.addEventListener('step', (e) => { step = JSON.parse(e.data); onStep(step); dirty = true; });
  events.addEventListener('unit', (e) => addUnit(JSON.parse(e.data)));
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
    addUnit({serial: d.unit, verdict: d.verdict, reason: d.reason});
    measurementsDirty = true;
    log('unit ' + d.unit + ': ' + d.verdict + (d.reason ? ' - ' + d.reason : ''));
  });
  events.addEventListener('verdict', (e) => {
    showStatus(JSON.parse(e.data));
    // A run that ended before its units were judged (ERROR, ABORTED): each tile says so.
    for (const u of Object.values(units))
      if (!u.verdict) u.verdict = status.verdict, u.reason = status.reason;
    finishSteps(wholeRun(status.verdict));
    log('verdict: ' + status.verdict + (status.reason ? ' - ' + status.reason : ''));
    dirty = true;
    measurementsDirty = true;
    readyForNextScan();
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
  profiles = await (await fetch('/api/profiles')).json();
  for (const p of profiles) {
    const o = document.createElement('option');
    o.value = p.id;
    text(o, p.id + ' (' + Math.round(p.duration_s) + ' s)');
    o.title = p.description || '';
    $('profile').appendChild(o);
  }
  let last = null;
  try { last = localStorage.getItem(kProfileKey); } catch (e) { /* private mode */ }
  const keep = profiles.find((p) => p.id === last) || profiles.find((p) => p.id === 'acceptance');
  if (keep) $('profile').value = keep.id;
  await claim();
  connect();
  showRuns();
  $('unit').addEventListener('input', updateButtons);
  // A barcode scanner types the serial and Enter: Enter starts. While a run is on the field is
  // locked: a scan then is refused with a word, never appended.
  $('unit').addEventListener('keydown', (e) => {
    if (e.ctrlKey || e.altKey || e.metaKey) return;
    if (status.state === 'running') {
      if (e.key.length === 1 || e.key === 'Enter') { e.preventDefault(); refuseScan(); }
      return;
    }
    if (e.key === 'Enter') { e.preventDefault(); start(); }
  });
  // Keys typed with the focus nowhere (after a click on Stop, say) go to the serial field.
  document.addEventListener('keydown', (e) => {
    const t = e.target;
    if (t !== document.body || view.readOnly || e.ctrlKey || e.altKey || e.metaKey) return;
    if (status.state === 'running') {
      if (e.key.length === 1) { e.preventDefault(); refuseScan(); }
      return;
    }
    if (e.key.length === 1) {
      e.preventDefault();
      $('unit').focus();
      $('unit').value += e.key;
      updateButtons();
    }
  });
  $('profile').addEventListener('change', () => {
    try { localStorage.setItem(kProfileKey, $('profile').value); } catch (e) { /* private mode */ }
    updateButtons();
  });
  $('start').addEventListener('click', start);
  $('stop').addEventListener('click', stop);
  $('confirm-yes').addEventListener('click', () => { $('confirm').close(); post('/api/confirm', {yes: true}); });
  $('confirm-no').addEventListener('click', () => { $('confirm').close(); post('/api/confirm', {yes: false}); });
  setInterval(frame, 50);
}

init();
