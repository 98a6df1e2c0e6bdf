// The report's interactive 3D view: the raw samples with the fitted ellipsoid, the calibrated ones
// with the reference sphere, turned with the mouse. Two files beside report.html, loaded as
// scripts (a page opened from the disk may not fetch a JSON file): report3d_data.js, the data, and
// report3d.js, the viewer (a canvas, no library and no WebGL: it shows in any browser and in a
// headless one, and the page asks for nothing outside its folder).
#include "hilbench/bench/report_page.hpp"

#include <Eigen/Dense>
#include <cmath>
#include <fstream>
#include <sstream>

#include "hilbench/analysis/calibration.hpp"
#include "hilbench/app/csv.hpp"
#include "hilbench/bench/runfiles.hpp"
#include "hilbench/core/io.hpp"

namespace hilbench::bench {

namespace fs = std::filesystem;

namespace {

constexpr size_t kViewPoints = 4000;  // per cloud: enough to see the shape, quick to turn

const char* kViewer =
    R"JS(// hilbench report: interactive 3D view of the calibration (written by hilbench).
'use strict';
(function () {
  const d = window.HILBENCH_3D, cv = document.getElementById('view3d');
  if (!d || !cv) return;
  const g = cv.getContext('2d');
  const state = window.hilbench3d = {yaw: 0.6, pitch: 0.45, zoom: 1, drawn: 0,
                                     show: {raw: true, cal: true, ellipsoid: true, sphere: true}};
  // The scene's extent: both clouds and the origin.
  let span = d.field;
  for (const p of d.raw.concat(d.cal)) span = Math.max(span, Math.abs(p[0]), Math.abs(p[1]), Math.abs(p[2]));
  function project(p) {
    const cy = Math.cos(state.yaw), sy = Math.sin(state.yaw), cp = Math.cos(state.pitch), sp = Math.sin(state.pitch);
    const x = cy * p[0] - sy * p[1], y = sy * p[0] + cy * p[1];
    const s = state.zoom * 0.42 * Math.min(cv.width, cv.height) / span;
    return [cv.width / 2 + s * x, cv.height / 2 - s * (cp * p[2] - sp * y)];
  }
  function polyline(pts, colour, width) {
    g.strokeStyle = colour;
    g.lineWidth = width || 1;
    g.beginPath();
    pts.forEach((p, i) => { const [x, y] = project(p); if (i) g.lineTo(x, y); else g.moveTo(x, y); });
    g.stroke();
  }
  // A wire ellipsoid: centre + S (r u) over parallels and meridians of the unit sphere u.
  function wire(centre, S, r, colour) {
    const at = (th, ph) => {
      const u = [Math.cos(th) * Math.cos(ph), Math.sin(th) * Math.cos(ph), Math.sin(ph)];
      return [0, 1, 2].map((i) => centre[i] + r * (S[i][0] * u[0] + S[i][1] * u[1] + S[i][2] * u[2]));
    };
    for (let k = -2; k <= 2; ++k) {
      const line = [];
      for (let j = 0; j <= 48; ++j) line.push(at(j / 48 * 2 * Math.PI, k * Math.PI / 6));
      polyline(line, colour);
    }
    for (let k = 0; k < 6; ++k) {
      const line = [];
      for (let j = 0; j <= 24; ++j) line.push(at(k * Math.PI / 6, -Math.PI / 2 + j / 24 * Math.PI));
      polyline(line, colour);
    }
  }
  function dots(pts, colour) {
    g.fillStyle = colour;
    for (const p of pts) { const [x, y] = project(p); g.fillRect(x - 1, y - 1, 2.2, 2.2); }
    state.drawn += pts.length;
  }
  function axes() {
    g.font = '13px DejaVu Sans, sans-serif';
    const L = span * 1.05, tick = Math.pow(10, Math.floor(Math.log10(L)));
    [['x', [1, 0, 0], '#c0392b'], ['y', [0, 1, 0], '#1e8449'], ['z', [0, 0, 1], '#2e5cb8']].forEach(([n, v, c]) => {
      polyline([[-L * v[0], -L * v[1], -L * v[2]], [L * v[0], L * v[1], L * v[2]]], c, 1.5);
      const [x, y] = project([L * v[0], L * v[1], L * v[2]]);
      g.fillStyle = c;
      g.fillText(n + ' (G)', x + 4, y - 4);
      for (let t = -Math.floor(L / tick) * tick; t <= L; t += tick) {
        if (Math.abs(t) < 1e-12) continue;
        const [tx, ty] = project([t * v[0], t * v[1], t * v[2]]);
        g.fillRect(tx - 1.5, ty - 1.5, 3, 3);
        g.fillText(Number(t.toPrecision(2)).toString(), tx + 3, ty + 12);
      }
    });
  }
  function draw() {
    state.drawn = 0;
    g.fillStyle = '#fff';
    g.fillRect(0, 0, cv.width, cv.height);
    axes();
    if (state.show.sphere) wire([0, 0, 0], [[1, 0, 0], [0, 1, 0], [0, 0, 1]], d.field, 'rgba(30,132,73,0.55)');
    if (state.show.ellipsoid) wire(d.offset, d.S, d.field, 'rgba(120,30,20,0.6)');
    if (state.show.raw) dots(d.raw, 'rgba(200,60,40,0.75)');
    if (state.show.cal) dots(d.cal, 'rgba(30,90,200,0.75)');
  }
  let drag = null;
  cv.addEventListener('mousedown', (e) => { drag = [e.clientX, e.clientY]; });
  window.addEventListener('mouseup', () => { drag = null; });
  window.addEventListener('mousemove', (e) => {
    if (!drag) return;
    state.yaw += (e.clientX - drag[0]) * 0.01;
    state.pitch = Math.max(-1.5, Math.min(1.5, state.pitch + (e.clientY - drag[1]) * 0.01));
    drag = [e.clientX, e.clientY];
    draw();
  });
  cv.addEventListener('wheel', (e) => {
    e.preventDefault();
    state.zoom = Math.max(0.3, Math.min(8, state.zoom * (e.deltaY < 0 ? 1.15 : 1 / 1.15)));
    draw();
  }, {passive: false});
  for (const k of Object.keys(state.show)) {
    const box = document.getElementById('show-' + k);
    if (box) box.addEventListener('change', () => { state.show[k] = box.checked; draw(); });
  }
  draw();
})();
)JS";

std::string js_vec(const Eigen::Vector3d& v) {
  char b[96];
  std::snprintf(b, sizeof b, "[%.6g,%.6g,%.6g]", v.x(), v.y(), v.z());
  return b;
}

}  // namespace

bool write_report3d(const fs::path& dir) {
  const fs::path cal_file = dir / "calibration.json";
  if (!fs::exists(cal_file) || !app::csv_exists((dir / "mag.csv").string())) return false;
  const nlohmann::json cj = load_json_file(cal_file.string());
  const analysis::Calibration cal = analysis::calibration_from_json(cj);
  const double field = model_field_gauss(cj, cal);
  // Only the samples shown are kept: a stride from the file's size (a row is 40-50 bytes), so a
  // long run's mag.csv is read once and never held.
  const std::string mag = (dir / "mag.csv").string();
  const size_t stride = std::max<size_t>(1, app::csv_text_bytes(mag) / 45 / kViewPoints);
  std::vector<Eigen::Vector3d> raw;
  size_t jx = 0, jy = 0, jz = 0, row = 0;
  app::for_each_row(
      mag,
      [&](const std::vector<std::string>& columns) {
        const app::Table head{columns, {}};
        jx = head.column("x_gauss"), jy = head.column("y_gauss"), jz = head.column("z_gauss");
      },
      [&](std::span<const double> r, int) {
        if (row++ % stride == 0) raw.emplace_back(r[jx], r[jy], r[jz]);
      });
  if (raw.empty()) return false;
  std::string pr, pc;
  for (size_t i = 0; i < raw.size(); ++i) {
    if (!pr.empty()) pr += ',', pc += ',';
    pr += js_vec(raw[i]);
    pc += js_vec(cal.apply(raw[i]));
  }
  const Eigen::Matrix3d S = cal.matrix.inverse();  // raw = S h + offset: the fitted ellipsoid
  std::string s_rows;
  for (int r = 0; r < 3; ++r) {
    if (r) s_rows += ',';
    s_rows += js_vec(S.row(r).transpose());
  }
  char head[64];
  std::snprintf(head, sizeof head, "%.6g", field);
  std::ostringstream o;
  o << "window.HILBENCH_3D = {method: \""
    << (cal.method == "truth" || cal.method == "ellipsoid" || cal.method == "paper" ? cal.method
                                                                                    : "?")
    << "\", field: " << head << ", offset: " << js_vec(cal.offset) << ", S: [" << s_rows
    << "],\n raw: [" << pr << "],\n cal: [" << pc << "]};\n";
  core::write_file((dir / "report3d_data.js").string(), o.str());
  core::write_file((dir / "report3d.js").string(), kViewer);
  return true;
}

}  // namespace hilbench::bench
