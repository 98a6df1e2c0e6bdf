// report.html: the page of a run or a unit, and the summary page of a several-unit run. Numbers
// are results.json's, shown as written there; every string is escaped.
#include "hilbench/bench/report_page.hpp"

#include "hilbench/bench/runfiles.hpp"
#include "hilbench/core/error.hpp"
#include "hilbench/core/io.hpp"
#include "hilbench/core/outcome.hpp"

#include <cstdio>
#include <cstdlib>
#include <fstream>
#include <sstream>
#include <utility>

namespace hilbench::bench {

namespace fs = std::filesystem;

namespace {

std::string esc(const std::string& s) {
  std::string o;
  for (char c : s)
    o += c == '<'   ? "&lt;"
         : c == '>' ? "&gt;"
         : c == '&' ? "&amp;"
         : c == '"' ? "&quot;"
                    : std::string(1, c);
  return o;
}

std::string num(const nlohmann::json& v) {
  if (v.is_string()) return esc(v.get<std::string>());  // SN-42, not "SN-42"
  if (!v.is_number()) return v.is_null() ? "" : esc(v.dump());
  char b[32];
  std::snprintf(b, sizeof b, "%.4g", v.get<double>());
  return b;
}

// Every fit side by side: what it found (offset, matrix, radii, misalignment) and its gates; the
// gates that decide the verdict are the used fit's.
void calibration_table(std::ostream& h, const nlohmann::json& cal) {
  auto vec = [](const nlohmann::json& v) {
    std::string s;
    for (const auto& x : v) s += (s.empty() ? "" : ", ") + num(x);
    return s;
  };
  h << "<h2>Calibration</h2>\n<table><tr><th>method</th><th>residual RMS (%)</th><th>offset "
       "(gauss)</th><th>matrix (calibrated = M (raw &minus; offset))</th><th>radii (gauss)</th>"
       "<th>misalignment (deg: roll, pitch, yaw)</th><th>quality gates</th></tr>\n";
  const nlohmann::json methods = cal.value("methods", nlohmann::json::object());
  for (const auto& [name, c] : methods.items()) {
    h << "<tr><td>" << esc(name) << (name == cal.value("best", "") ? " (used)" : "") << "</td>";
    if (c.contains("error")) {
      h << "<td colspan=6>" << esc(c["error"].get<std::string>()) << "</td></tr>\n";
      continue;
    }
    h << "<td>" << num(c["residual_rms_pct"]) << "</td><td>" << vec(c["offset"]) << "</td><td>";
    for (const auto& row : c.value("matrix", nlohmann::json::array())) h << vec(row) << "<br>";
    h << "</td><td>" << vec(c.value("radii", nlohmann::json::array())) << "</td><td>";
    if (c.contains("misalignment_deg"))
      for (const char* k : {"roll", "pitch", "yaw"})
        h << num(c["misalignment_deg"].value(k, nlohmann::json())) << (k[0] == 'y' ? "" : ", ");
    h << "</td><td>";
    for (const auto& [g, v] : c["quality"].items())
      h << "<span class=\"" << (v.value("pass", false) ? "" : "FAIL") << "\">" << esc(g) << " "
        << num(v["value"]) << " " << esc(v.value("rule", "")) << " " << num(v["limit"])
        << "</span><br>";
    h << "</td></tr>\n";
  }
  h << "</table>\n";
}

// The used fit read as a datasheet states a sensor (docs/method.md): the offset in gauss, nT and
// the HMR2300R's counts, scale factors, non-orthogonality and misalignment, each with its 1 sigma;
// then the heading error a compass shows before and after.
void datasheet_table(std::ostream& h, const nlohmann::json& res) {
  const nlohmann::json& cal = res["calibration"];
  const std::string best = cal.value("best", "");
  const nlohmann::json c =
      cal.value("methods", nlohmann::json::object()).value(best, nlohmann::json::object());
  if (!c.contains("offset") || !c.contains("scale_factors")) return;
  auto pm = [](const nlohmann::json& v, const nlohmann::json* sd, double k, const char* fmt) {
    char b[96];
    if (!v.is_number()) return std::string();
    if (sd && sd->is_number())
      std::snprintf(b, sizeof b, fmt, k * v.get<double>(), k * sd->get<double>());
    else
      std::snprintf(b, sizeof b, "%.6g", k * v.get<double>());
    return std::string(b);
  };
  const nlohmann::json none;
  auto sigma = [&](const char* key, const nlohmann::json& index) -> const nlohmann::json* {
    if (!c.contains(key)) return nullptr;
    const auto& s = c[key];
    if (index.is_number()) return &s.at(index.get<size_t>());
    return s.contains(index.get<std::string>()) ? &s[index.get<std::string>()] : nullptr;
  };
  h << "<h2>Calibration, as a datasheet states it (" << esc(best)
    << " fit, &plusmn; 1&sigma;)</h2>\n<table><tr><th></th><th>x</th><th>y</th><th>z</th></tr>\n";
  const struct {
    const char* label;
    double k;
    const char* fmt;
  } offsets[] = {{"offset (gauss)", 1.0, "%.6f &plusmn; %.2g"},
                 {"offset (nT)", 1e5, "%.1f &plusmn; %.2g"},
                 {"offset (HMR2300R counts, 15,000 = 1 G)", 15000.0, "%.1f &plusmn; %.2g"}};
  for (const auto& o : offsets) {
    h << "<tr><td>" << o.label << "</td>";
    for (size_t i = 0; i < 3; ++i)
      h << "<td>" << pm(c["offset"][i], sigma("offset_sigma", i), o.k, o.fmt) << "</td>";
    h << "</tr>\n";
  }
  h << "<tr><td>scale factor (1: reads the field 1:1)</td>";
  for (size_t i = 0; i < 3; ++i)
    h << "<td>"
      << pm(c["scale_factors"][i], sigma("scale_factors_sigma", i), 1.0, "%.5f &plusmn; %.2g")
      << "</td>";
  h << "</tr>\n<tr><td>non-orthogonality (deg): pairs xy, xz, yz</td>";
  for (const char* k : {"xy", "xz", "yz"})
    h << "<td>" << k << ": "
      << pm(c["non_orthogonality_deg"].value(k, none), sigma("non_orthogonality_sigma_deg", k), 1.0,
            "%.3f &plusmn; %.2g")
      << "</td>";
  h << "</tr>\n";
  if (c.contains("misalignment_deg")) {
    h << "<tr><td>rotation on the table (deg): roll, pitch, yaw</td>";
    for (const char* k : {"roll", "pitch", "yaw"})
      h << "<td>" << pm(c["misalignment_deg"].value(k, none), nullptr, 1.0, "") << "</td>";
    h << "</tr>\n";
  }
  h << "</table>\n<p class=\"what\">calibrated = M (raw &minus; offset). With S = "
       "M<sup>&minus;1</sup> "
       "the sensor reads raw = S h + offset: axis i's scale factor is |row i of S|, the "
       "non-orthogonality of two axes is 90&deg; minus the angle between their rows. 1&sigma; from "
       "the fit's covariance under white noise (docs/method.md).</p>\n";
  if (res.contains("heading_deg")) {
    const auto& hd = res["heading_deg"];
    h << "<h2>Heading error (a compass's, tilt from truth)</h2>\n<table><tr><th></th><th>RMS "
         "(deg)</th><th>max (deg)</th><th>samples at holds</th></tr>\n";
    for (const char* k : {"raw", "calibrated"})
      h << "<tr><td>" << (k[0] == 'r' ? "field as sent" : "calibrated field") << "</td><td>"
        << num(hd[k].value("rms", none)) << "</td><td>" << num(hd[k].value("max", none))
        << "</td><td>" << num(hd.value("held_samples", none)) << "</td></tr>\n";
    h << "</table>\n";
  }
}

// The interactive view (report3d.cpp's files beside the page).
void view3d(std::ostream& h) {
  h << "<h2>3D view</h2>\n<p>Drag to turn, wheel to zoom. <label><input type=checkbox id=show-raw "
       "checked> raw samples (red)</label> <label><input type=checkbox id=show-ellipsoid checked> "
       "fitted ellipsoid</label> <label><input type=checkbox id=show-cal checked> calibrated "
       "(blue)</label> <label><input type=checkbox id=show-sphere checked> reference field "
       "sphere (green)</label></p>\n<canvas id=view3d width=1000 height=640 "
       "style=\"border:1px solid #ddd;max-width:100%;cursor:grab\"></canvas>\n"
       "<script src=\"report3d_data.js\"></script><script src=\"report3d.js\"></script>\n";
}

const char* kStyle =
    "<style>body{font-family:DejaVu Sans,sans-serif;margin:2em;max-width:1250px}"
    "table{border-collapse:collapse}td,th{border:1px solid #ccc;padding:3px 8px;text-align:right}"
    "th{background:#f3f3f3}td:first-child{text-align:left}.FAIL{color:#cf222e;font-weight:bold}"
    ".ERROR,.ABORTED{color:#9a6700;font-weight:bold}.PASS{color:#1a7f37}"
    ".MARGINAL{color:#9a6700}img{width:100%;border:1px solid #ddd;margin:6px 0}"
    "td.what{text-align:left;color:#555;font-size:90%}figure{margin:0 0 1.5em 0}"
    "figcaption{color:#444}p.what{color:#555;font-size:90%}</style>";

// The steps as the run took them (steps.csv: a run's, or for a unit its run's two folders up).
void step_timeline(std::ostream& h, const fs::path& dir, const nlohmann::json& man) {
  fs::path p = dir / "steps.csv";
  if (!fs::exists(p)) p = dir.parent_path().parent_path() / "steps.csv";
  const std::vector<StepStart> rows = read_steps(p.string());
  if (rows.empty()) return;
  const double end_s = man.value("simulated_seconds", rows.back().t_s);
  const std::string file = man.value("profile", nlohmann::json::object()).value("file", "");
  h << "<h2>Step timeline</h2>\n<table><tr><th>step</th><th>kind</th><th>what</th><th>profile "
       "line</th><th>start (s)</th><th>duration (s)</th></tr>\n";
  for (size_t i = 0; i < rows.size(); ++i) {
    const double next = i + 1 < rows.size() ? rows[i + 1].t_s : end_s;
    char t[64];
    std::snprintf(t, sizeof t, "%.2f</td><td>%.2f", rows[i].t_s, next - rows[i].t_s);
    h << "<tr><td>" << rows[i].step << "</td><td style=\"text-align:left\">" << esc(rows[i].kind)
      << "</td><td style=\"text-align:left\">" << esc(rows[i].what) << "</td><td>"
      << esc(fs::path(file).filename().string()) << ":" << rows[i].line << "</td><td>" << t
      << "</td></tr>\n";
  }
  h << "</table>\n";
}

const std::vector<std::pair<std::string, std::string>> kCaptions = {
    {"cloud_3d.png",
     "Samples taken while the table held still, raw (red) with the fitted ellipsoid (dark red "
     "wire) and calibrated (blue) with the sphere of the model field's magnitude (green): "
     "calibrated samples lie on it when hard and soft iron are removed."},
    {"cloud_xy.png",
     "All samples on the sensor's x-y plane at equal scales: the calibrated ones fill the disc of "
     "the model field's radius (green circle), the raw ones the shadow of the fitted ellipsoid "
     "(dark red outline)."},
    {"cloud_yz.png", "The same on the y-z plane."},
    {"field_norm.png",
     "|B| of every sample against time, calibrated (blue) and raw (red, where it falls within the "
     "scale), with the model field (green) and the residual gate's \u00b11.5 % band (orange), "
     "on the calibrated samples' scale."},
    {"residual_histogram.png",
     "Histogram of the calibrated |B| against the model field (% of it), samples taken while the "
     "table held, with the residual gate's \u00b11.5 % (orange; the gate is on the RMS)."},
    {"coverage.png",
     "The 48 equal-area cells of the sphere the coverage gate counts (6 bands of equal "
     "sin(elevation), 8 sectors of azimuth): blue squares hit, red crosses empty."},
    {"filter_x.png",
     "The x axis before (grey) and after (blue) the Kalman filter, against the field the table's "
     "truth attitude implies (green); the RMS errors against it in the legend."},
    {"filter_x_zoom.png",
     "The same over the 4 s in which the expected field changes most (the same window for all "
     "three axes), every sample drawn: where the filter has to follow the motion (the legend's RMS "
     "errors are the whole run's)."},
    {"filter_y.png", "The y axis (the roll spin shows here), as the x axis above."},
    {"filter_y_zoom.png", "The y axis in the same 4 s window."},
    {"filter_z.png", "The z axis, as the x axis above."},
    {"filter_z_zoom.png", "The z axis in the same 4 s window."},
    {"filter_y_error.png",
     "The y axis error against truth before and after the filter, at the filtered error's scale; "
     "jump points the filter rejected are marked (those beyond the scale are off the chart)."},
    {"roll.png",
     "Roll computed from the field (the paper's eq 3, with the table's pitch and yaw) against the "
     "table's roll, from the calibrated and from the filtered samples."},
    {"table.png",
     "Each axis's commanded target and its measured angle (table.csv); during a sine step the "
     "target drawn is the profile's sine from the step's start (steps.csv)."},
    {"following_error.png",
     "Each axis's measured angle minus its target where the controller is judged by it: at the "
     "holds the settling and positioning error, in the sines the tracking error against the "
     "profile's sine (a controller that ramps the amplitude in, as the simulated one does over "
     "the first period, shows it there). Moves and spins are left out: the distance still to go "
     "says nothing of the controller (table.png shows them)."},
    {"heading_error.png",
     "A compass's heading error at every sample taken while the table held still: the field as "
     "the sensor sent it (red) and calibrated (blue), each tilt-compensated with the table's roll "
     "and pitch and compared with the reference field's heading at the same attitude; RMS in the "
     "legend (results.json heading_error_raw_deg, heading_error_cal_deg)."},
};

std::string plot_caption(const std::string& png) {
  const std::string name = fs::path(png).filename().string();
  for (const auto& [n, c] : kCaptions)
    if (n == name) return c;
  return "";
}

}  // namespace

void write_units_page(const fs::path& dir, const nlohmann::json& man, const nlohmann::json& res) {
  std::ostringstream h;
  const std::string verdict = res.value("verdict", man.value("outcome", "?"));
  h << "<!doctype html><html><head><meta charset=\"utf-8\"><title>hilbench run</title>" << kStyle
    << "</head><body>\n<h1>hilbench run: <span class=\"" << esc(verdict) << "\">" << esc(verdict)
    << "</span></h1>\n<p>" << esc(res.value("reason", "")) << "</p>\n<table>\n";
  for (const char* k : {"station", "operator", "code_version", "seed", "mode", "simulated_seconds"})
    if (man.contains(k)) h << "<tr><td>" << k << "</td><td>" << num(man[k]) << "</td></tr>\n";
  h << "</table>\n<h2>Units</h2>\n<table><tr><th>unit</th><th>verdict</th><th>reason</th><th>"
       "report</th></tr>\n";
  for (const auto& u : res.value("units", nlohmann::json::array())) {
    const std::string serial = u.value("serial", ""), v = u.value("verdict", "");
    h << "<tr><td>" << esc(serial) << "</td><td class=\"" << esc(v) << "\">" << esc(v)
      << "</td><td style=\"text-align:left\">" << esc(u.value("reason", ""))
      << "</td><td><a href=\"units/" << esc(serial) << "/report.html\">units/" << esc(serial)
      << "</a></td></tr>\n";
  }
  h << "</table>\n</body></html>\n";
  core::write_file((dir / "report.html").string(), h.str());
}

void write_report_page(const fs::path& dir, const nlohmann::json& man, const nlohmann::json& res,
                       const std::vector<std::string>& pngs, const std::string& why_no_plots) {
  std::ostringstream h;
  const std::string verdict = res.value("verdict", man.value("outcome", "?"));
  const auto ended = core::parse_outcome(verdict);
  const char* colour = ended == core::Outcome::kPass   ? "#1a7f37"
                       : ended == core::Outcome::kFail ? "#cf222e"
                                                       : "#9a6700";
  h << "<!doctype html><html><head><meta charset=\"utf-8\"><title>hilbench run "
    << esc(man.value("unit", "")) << "</title>" << kStyle << "</head><body>\n"
    << "<h1>hilbench run: <span style=\"color:" << colour << "\">" << esc(verdict)
    << "</span></h1>\n<p>" << esc(res.value("reason", man.value("reason", "")))
    << "</p>\n<table>\n";
  const nlohmann::json host = man.value("host", nlohmann::json::object());
  for (const char* k : {"unit", "station", "operator", "start_utc", "end_utc", "code_version",
                        "seed", "mode", "simulated_seconds"}) {
    if (man.contains(k))
      h << "<tr><td>" << k << "</td><td>" << num(man[k]) << "</td></tr>\n";
    else if (host.contains(k))
      h << "<tr><td>" << k << "</td><td>" << num(host[k]) << "</td></tr>\n";
  }
  if (man.contains("profile"))
    h << "<tr><td>profile</td><td>" << esc(man["profile"].value("name", "")) << " (sha256 "
      << esc(man["profile"].value("sha256", "").substr(0, 12)) << "…)</td></tr>\n";
  h << "</table>\n<h2>Measurements</h2>\n<table><tr><th>measurement</th><th>value</th><th>unit</"
       "th><th>limit</th><th>margin</th><th>outcome</th><th>what it is</th></tr>\n";
  for (const auto& m : res.value("measurements", nlohmann::json::array()))
    h << "<tr><td>" << esc(m.value("name", "")) << "</td><td>" << num(m["value"]) << "</td><td>"
      << esc(m.value("unit", "")) << "</td><td>" << esc(m.value("limit", "")) << "</td><td>"
      << (m.contains("margin") ? num(m["margin"]) : "") << "</td><td class=\""
      << esc(m.value("outcome", "")) << "\">" << esc(m.value("outcome", ""))
      << "</td><td class=\"what\">" << esc(m.value("description", "")) << "</td></tr>\n";
  h << "</table>\n";
  if (res.contains("calibration")) {
    datasheet_table(h, res);
    calibration_table(h, res["calibration"]);
  }
  if (write_report3d(dir)) view3d(h);
  step_timeline(h, dir, man);
  h << "<h2>Plots</h2>\n";
  if (!why_no_plots.empty()) h << "<p><em>No plots: " << esc(why_no_plots) << ".</em></p>\n";
  for (const auto& p : pngs)
    h << "<figure><img src=\"" << esc(p) << "\" alt=\"" << esc(p) << "\"><figcaption>"
      << esc(plot_caption(p)) << "</figcaption></figure>\n";
  h << "</body></html>\n";
  core::write_file((dir / "report.html").string(), h.str());
}

}  // namespace hilbench::bench
