#include "hilbench/bench/profile.hpp"

#include "hilbench/bench/verdict.hpp"
#include "hilbench/core/lookup.hpp"

#include "yaml_check.hpp"

#include "hilbench/core/io.hpp"
#include "hilbench/sensors/devices.hpp"

#include <yaml-cpp/yaml.h>

#include <algorithm>
#include <cmath>
#include <cstdio>
#include <filesystem>
#include <fstream>
#include <set>
#include <sstream>

namespace hilbench::bench {

namespace {

constexpr double kPi = 3.141592653589793;

using Ctx = YamlChecker;
namespace fs = std::filesystem;

int axis_index(const Ctx& c, const YAML::Node& n) {
  const std::string s = c.text(n, "sine axis");
  for (int a = 0; a < 3; ++a)
    if (s == turntable::kAxisNames[a]) return a;
  c.fail(n, "sine axis: '" + s + "' is not roll, pitch or yaw");
}

// A typo must not make a run that never ends or eats the machine: at most this many steps after
// expansion, this long a step, this far a target (100 turns of a continuous axis), this long a
// profile in all, this large a profile file.
constexpr size_t kMaxSteps = 100000;
constexpr double kMaxStepS = 86400;
constexpr double kMaxAngleDeg = 36000;
constexpr double kMaxProfileS = 7 * 86400;
constexpr uintmax_t kMaxProfileBytes = 8u << 20;

double positive_duration(const Ctx& c, const YAML::Node& n, const std::string& what) {
  const double v = c.positive(n, what);
  if (v > kMaxStepS)
    c.fail(n, what + ": " + n.Scalar() + " s is more than a day (" + Ctx::fmt(kMaxStepS) +
                  " s); a longer soak is a repeat");
  return v;
}

void parse_steps(const Ctx& c, const YAML::Node& steps, Profile& p, double rate, double accel,
                 std::array<double, 3>& last, int depth) {
  if (!steps.IsSequence()) c.fail(steps, "steps: expected a list");
  for (const auto& item : steps) {
    if (!item.IsMap() || item.size() != 1)
      c.fail(item,
             "step: expected one of 'move', 'hold', 'sine', 'rate', 'sweep', 'repeat', "
             "'sphere_coverage' with its settings");
    const std::string kind = item.begin()->first.as<std::string>();
    const YAML::Node s = item.begin()->second;
    const int line = item.Mark().line + 1;
    if (kind == "move") {
      c.keys(s, "move", {"roll_deg", "pitch_deg", "yaw_deg", "rate_dps", "accel_dps2"});
      Step st;
      st.kind = Step::Kind::kMove;
      st.line = line;
      st.target_deg = last;
      const char* names[3] = {"roll_deg", "pitch_deg", "yaw_deg"};
      for (int a = 0; a < 3; ++a)
        if (s[names[a]])
          st.target_deg[a] =
              c.within(s[names[a]], std::string("move ") + names[a], -kMaxAngleDeg, kMaxAngleDeg);
      st.rate_dps = s["rate_dps"] ? c.positive(s["rate_dps"], "move rate_dps") : rate;
      st.accel_dps2 = s["accel_dps2"] ? c.positive(s["accel_dps2"], "move accel_dps2") : accel;
      last = st.target_deg;
      p.steps.push_back(st);
    } else if (kind == "hold") {
      c.keys(s, "hold", {"duration_s"});
      Step st;
      st.kind = Step::Kind::kHold;
      st.line = line;
      st.duration_s = positive_duration(c, c.need(s, "duration_s", "hold"), "hold duration_s");
      p.steps.push_back(st);
    } else if (kind == "sine") {
      c.keys(s, "sine", {"axis", "amplitude_deg", "frequency_hz", "duration_s", "offset_deg"});
      Step st;
      st.kind = Step::Kind::kSine;
      st.line = line;
      st.axis = axis_index(c, c.need(s, "axis", "sine"));
      st.amplitude_deg = c.positive(c.need(s, "amplitude_deg", "sine"), "sine amplitude_deg");
      st.frequency_hz = c.positive(c.need(s, "frequency_hz", "sine"), "sine frequency_hz");
      st.duration_s = positive_duration(c, c.need(s, "duration_s", "sine"), "sine duration_s");
      st.offset_deg = s["offset_deg"] ? c.within(s["offset_deg"], "sine offset_deg", -kMaxAngleDeg,
                                                 kMaxAngleDeg)
                                      : last[st.axis];
      p.steps.push_back(st);
    } else if (kind == "sphere_coverage") {
      // Attitudes whose body x axis points along a Fibonacci lattice, roll from an independent
      // low-discrepancy sequence: an even spread of orientations, so the field covers the sensor's
      // sphere.
      c.keys(s, "sphere_coverage", {"points", "hold_s", "rate_dps", "accel_dps2", "max_pitch_deg"});
      const double npts =
          c.positive(c.need(s, "points", "sphere_coverage"), "sphere_coverage points");
      if (npts < 6 || npts > 500 || npts != std::floor(npts))
        c.fail(s["points"], "sphere_coverage points: a whole number from 6 to 500");
      const double hold = s["hold_s"] ? c.positive(s["hold_s"], "sphere_coverage hold_s") : 0.5;
      const double r = s["rate_dps"] ? c.positive(s["rate_dps"], "sphere_coverage rate_dps") : rate;
      const double acc =
          s["accel_dps2"] ? c.positive(s["accel_dps2"], "sphere_coverage accel_dps2") : accel;
      const double max_pitch = s["max_pitch_deg"]
                                   ? c.positive(s["max_pitch_deg"], "sphere_coverage max_pitch_deg")
                                   : 80.0;
      const int n = static_cast<int>(npts);
      const double golden = kPi * (3.0 - std::sqrt(5.0));
      for (int k = 0; k < n; ++k) {
        const double z = 1.0 - 2.0 * (k + 0.5) / n;
        const double yaw = std::remainder(golden * k * 180.0 / kPi, 360.0);
        const double pitch = std::clamp(std::asin(z) * 180.0 / kPi, -max_pitch, max_pitch);
        // Roll from a sequence independent of the golden angle (that one already sets the azimuth):
        // the R2 sequence's second coordinate, 1/rho^2 with rho the plastic number.
        const double roll = std::remainder(360.0 * k * 0.5698402909980532, 360.0);
        Step mv;
        mv.kind = Step::Kind::kMove;
        mv.line = line;
        mv.target_deg = {roll, pitch, yaw};
        mv.rate_dps = r;
        mv.accel_dps2 = acc;
        mv.label = "sphere point " + std::to_string(k + 1) + "/" + std::to_string(n);
        p.steps.push_back(mv);
        Step h;
        h.kind = Step::Kind::kHold;
        h.line = line;
        h.duration_s = hold;
        h.label = mv.label;
        p.steps.push_back(h);
        last = mv.target_deg;
      }
    } else if (kind == "rate") {
      c.keys(s, "rate", {"axis", "rate_dps", "duration_s", "accel_dps2"});
      Step st;
      st.kind = Step::Kind::kRate;
      st.line = line;
      st.axis = axis_index(c, c.need(s, "axis", "rate"));
      st.rate_dps = c.number(c.need(s, "rate_dps", "rate"), "rate rate_dps");
      st.duration_s = positive_duration(c, c.need(s, "duration_s", "rate"), "rate duration_s");
      st.accel_dps2 = s["accel_dps2"] ? c.positive(s["accel_dps2"], "rate accel_dps2") : accel;
      p.steps.push_back(st);
    } else if (kind == "sweep") {
      // A stepped-frequency sine sweep: `steps` sines from f_start to f_end (geometric), `cycles`
      // each.
      c.keys(s, "sweep",
             {"axis", "amplitude_deg", "f_start_hz", "f_end_hz", "steps", "cycles", "offset_deg"});
      const int axis = axis_index(c, c.need(s, "axis", "sweep"));
      const double amp = c.positive(c.need(s, "amplitude_deg", "sweep"), "sweep amplitude_deg");
      const double f0 = c.positive(c.need(s, "f_start_hz", "sweep"), "sweep f_start_hz");
      const double f1 = c.positive(c.need(s, "f_end_hz", "sweep"), "sweep f_end_hz");
      const double n = s["steps"] ? c.positive(s["steps"], "sweep steps") : 5;
      const double cycles = s["cycles"] ? c.positive(s["cycles"], "sweep cycles") : 3;
      if (n != std::floor(n) || n > 100)
        c.fail(s["steps"], "sweep steps: a whole number from 1 to 100");
      const double offset = s["offset_deg"] ? c.within(s["offset_deg"], "sweep offset_deg",
                                                       -kMaxAngleDeg, kMaxAngleDeg)
                                            : last[axis];
      for (int k = 0; k < static_cast<int>(n); ++k) {
        Step st;
        st.kind = Step::Kind::kSine;
        st.line = line;
        st.axis = axis;
        st.amplitude_deg = amp;
        st.offset_deg = offset;
        st.frequency_hz = n > 1 ? f0 * std::pow(f1 / f0, k / (n - 1)) : f0;
        st.duration_s = cycles / st.frequency_hz;
        char lbl[64];
        std::snprintf(lbl, sizeof lbl, "sweep %d/%d, %.3g Hz", k + 1, static_cast<int>(n),
                      st.frequency_hz);
        st.label = lbl;
        p.steps.push_back(st);
      }
    } else if (kind == "repeat") {
      c.keys(s, "repeat", {"count", "steps"});
      const double count = c.positive(c.need(s, "count", "repeat"), "repeat count");
      if (count != std::floor(count) || count > 10000)
        c.fail(s["count"], "repeat count: a whole number from 1 to 10000");
      if (depth >= 4) c.fail(item, "repeat: nested more than 4 deep");
      for (int k = 0; k < static_cast<int>(count); ++k) {
        parse_steps(c, c.need(s, "steps", "repeat"), p, rate, accel, last, depth + 1);
        if (p.steps.size() > kMaxSteps)
          c.fail(item, "repeat: the profile expands to more than " + std::to_string(kMaxSteps) +
                           " steps");
      }
    } else {
      c.fail(item, "unknown step '" + kind +
                       "' (steps: move, hold, sine, rate, sweep, repeat, sphere_coverage)");
    }
    if (depth == 0 && p.steps.size() > kMaxSteps)  // within a repeat, the repeat says so
      c.fail(item, "the profile has more than " + std::to_string(kMaxSteps) + " steps");
  }
  if (p.steps.empty()) c.fail(steps, "steps: the profile has no steps");
}

void parse_limits(const Ctx& c, const YAML::Node& l, Profile& p) {
  if (!l.IsSequence()) c.fail(l, "limits: expected a list");
  for (const auto& e : l) {
    c.keys(e, "limit", {"name", "unit", "low", "high", "marginal", "modes"});
    Limit lim;
    lim.file = c.file;
    lim.line = e.Mark().line + 1;
    lim.name = c.text(c.need(e, "name", "limit"), "limit name");
    if (e["unit"]) lim.unit = c.text(e["unit"], "limit unit");
    if (e["low"]) lim.low = c.number(e["low"], "limit low");
    if (e["high"]) lim.high = c.number(e["high"], "limit high");
    if (e["marginal"]) lim.marginal = c.number(e["marginal"], "limit marginal");
    if (const auto m = e["modes"]) {
      if (!m.IsSequence() || m.size() == 0)
        c.fail(m, "limit '" + lim.name + "': modes: a list of simulated, hardware");
      lim.simulated = lim.hardware = false;
      for (const auto& x : m) {
        const std::string mode = c.text(x, "limit mode");
        if (mode == "simulated")
          lim.simulated = true;
        else if (mode == "hardware")
          lim.hardware = true;
        else
          c.fail(x, "limit '" + lim.name + "': mode '" + mode + "' (allowed: simulated, hardware)");
      }
    }
    if (!lim.low && !lim.high) c.fail(e, "limit '" + lim.name + "': give low, high or both");
    if (lim.low && lim.high && *lim.low > *lim.high)
      c.fail(e, "limit '" + lim.name + "': low is above high");
    p.limits.push_back(lim);
  }
}

}  // namespace

void check_regular_file(const std::string& path, uintmax_t max_bytes) {
  std::error_code ec;
  const auto st = fs::status(path, ec);
  if (ec || !fs::exists(st)) throw ProfileError(path + ": cannot open (no such file)");
  try {
    core::require_regular_file(path);
  } catch (const std::runtime_error& e) {
    throw ProfileError(e.what());
  }
  const auto size = fs::file_size(path, ec);
  if (!ec && size > max_bytes)
    throw ProfileError(path + ": " + std::to_string(size) + " bytes, more than the " +
                       std::to_string(max_bytes >> 20) + " MiB a configuration file may have");
}

YAML::Node load_yaml_file(const std::string& path) {
  check_regular_file(path, kMaxProfileBytes);
  try {
    return YAML::LoadFile(path);
  } catch (const YAML::BadFile&) {
    throw ProfileError(path + ": cannot open");
  } catch (const YAML::ParserException& e) {
    throw ProfileError(path + ":" + std::to_string(e.mark.line + 1) + ": YAML syntax: " + e.msg);
  }
}

double move_time_s(double d, double v, double a) {
  d = std::abs(d);
  if (d <= 0) return 0;
  if (d < v * v / a) return 2 * std::sqrt(d / a);  // triangular
  return d / v + v / a;
}

std::vector<double> Profile::step_durations_s() const {
  std::vector<double> out;
  std::array<double, 3> at{0, 0, 0};
  for (const auto& s : steps) {
    double t = 0;
    switch (s.kind) {
      case Step::Kind::kMove:
        for (int a = 0; a < 3; ++a)
          t = std::max(t, move_time_s(s.target_deg[a] - at[a], s.rate_dps, s.accel_dps2));
        at = s.target_deg;
        break;
      case Step::Kind::kHold:
        t = s.duration_s;
        break;
      case Step::Kind::kSine:
        t = s.duration_s + 1.0;
        break;
      case Step::Kind::kRate:
        t = s.duration_s + 2 * std::abs(s.rate_dps) / s.accel_dps2;
        break;
    }
    out.push_back(t);
  }
  return out;
}

double Profile::nominal_duration_s() const {
  double t = 0;
  for (const double d : step_durations_s()) t += d;
  return t;
}

namespace {
constexpr const char* const kStepKindNames[] = {"move", "hold", "sine", "rate"};
static_assert(std::size(kStepKindNames) == static_cast<size_t>(Step::Kind::kRate) + 1,
              "one entry per enumerator");
}  // namespace

const char* step_kind_name(Step::Kind k) {
  return core::at(kStepKindNames, k, "step");
}

std::string step_label(const Step& s) {
  return s.label.empty() ? step_kind_name(s.kind) : s.label;
}

namespace {
Profile parse_profile_file(const std::string& path) {
  check_regular_file(path, kMaxProfileBytes);
  std::string bytes;
  try {
    bytes = core::read_file(path);
  } catch (const std::runtime_error& e) {
    throw ProfileError(e.what());
  }
  Ctx c{path};
  YAML::Node root;
  try {
    root = YAML::Load(bytes);
  } catch (const YAML::ParserException& e) {
    throw ProfileError(path + ":" + std::to_string(e.mark.line + 1) + ": YAML syntax: " + e.msg);
  }
  if (!root || !root.IsMap())
    throw ProfileError(path + ":1: expected a mapping with name, steps, limits");
  c.keys(root, "profile",
         {"name", "description", "sensors", "defaults", "steps", "limits", "limits_file",
          "on_unit_failure", "informational_gates"});
  Profile p;
  p.file = path;
  p.sha256 = sha256_hex(bytes);
  p.name = c.text(c.need(root, "name", "profile"), "name");
  if (root["description"]) p.description = c.text(root["description"], "description");
  if (root["on_unit_failure"]) {
    p.on_unit_failure = c.text(root["on_unit_failure"], "on_unit_failure");
    if (p.on_unit_failure != "continue" && p.on_unit_failure != "abort")
      c.fail(root["on_unit_failure"], "on_unit_failure: continue or abort");
  }
  if (const auto s = root["sensors"]) {
    // One magnetometer model and one GNSS model, by name; each model judges its own settings.
    if (!s.IsMap()) c.fail(s, "sensors: expected a mapping of sensor models");
    for (auto it = s.begin(); it != s.end(); ++it) {
      const std::string model = it->first.as<std::string>();
      const YAML::Node h = it->second;
      const bool mag = sensors::is_magnetometer_model(model), gnss = sensors::is_gnss_model(model);
      if (!mag && !gnss)
        c.fail(it->first, "sensors: unknown sensor model '" + model +
                              "' (allowed: " + sensors::sensor_model_names() + ")");
      if (mag) {
        c.keys(h, "sensors." + model, {"format", "rate_hz"});
        p.mag.model = model;
        if (h["format"]) p.mag.format = c.text(h["format"], model + " format");
        if (h["rate_hz"]) {
          const double r = c.number(h["rate_hz"], model + " rate_hz");
          if (r != std::floor(r) || r < 1 || r > 10000)
            c.fail(h["rate_hz"], model + " rate_hz: " + h["rate_hz"].Scalar() + " is not a rate");
          p.mag.rate_hz = static_cast<int>(r);
        }
        if (const std::string why = sensors::magnetometer_model(model).check(p.mag); !why.empty())
          c.fail(h, model + ": " + why);
        continue;
      }
      c.keys(h, "sensors." + model, {"rate_hz", "baud", "output"});
      p.gnss.model = model;
      if (h["rate_hz"]) {
        const double r = c.number(h["rate_hz"], model + " rate_hz");
        if (r < 1 || r > 10 || r != std::floor(r))
          c.fail(h["rate_hz"], model + " rate_hz: a whole number from 1 to 10");
        p.gnss.rate_hz = static_cast<int>(r);
      }
      if (h["baud"]) {
        const double b = c.number(h["baud"], model + " baud");
        if (b != 9600 && b != 19200 && b != 38400 && b != 57600 && b != 115200 && b != 230400 &&
            b != 460800 && b != 921600)
          c.fail(h["baud"], model +
                                " baud: one of 9600, 19200, 38400, 57600, 115200, 230400, "
                                "460800, 921600");
        p.gnss.baud = static_cast<int>(b);
      }
      if (h["output"]) {
        p.gnss.output = c.text(h["output"], model + " output");
        if (p.gnss.output != "nmea" && p.gnss.output != "ubx")
          c.fail(h["output"], model + " output: '" + p.gnss.output + "' is not nmea or ubx");
      }
    }
  }
  double rate = 50, accel = 100;
  if (const auto d = root["defaults"]) {
    c.keys(d, "defaults", {"rate_dps", "accel_dps2"});
    if (d["rate_dps"]) rate = c.positive(d["rate_dps"], "defaults rate_dps");
    if (d["accel_dps2"]) accel = c.positive(d["accel_dps2"], "defaults accel_dps2");
  }
  std::array<double, 3> last{0, 0, 0};
  parse_steps(c, c.need(root, "steps", "profile"), p, rate, accel, last, 0);
  if (const double t_s = p.nominal_duration_s(); t_s > kMaxProfileS)
    c.fail(root["steps"], "steps: the profile runs " + Ctx::fmt(t_s) + " s, more than 7 days");
  if (const auto l = root["limits"]) parse_limits(c, l, p);
  if (const auto g = root["informational_gates"]) {
    if (!g.IsSequence()) c.fail(g, "informational_gates: expected a list of gate names");
    const auto& known = quality_gate_names();
    for (const auto& e : g) {
      const std::string name = c.text(e, "informational_gates entry");
      if (std::find(known.begin(), known.end(), name) == known.end()) {
        std::string list;
        for (const auto& k : known) list += (list.empty() ? "" : ", ") + k;
        c.fail(e, "informational_gates: unknown gate '" + name + "' (gates: " + list + ")");
      }
      p.informational_gates.push_back(name);
    }
  }
  if (const auto lf = root["limits_file"]) {
    // Relative to the profile's folder, so a profile and its limits travel together.
    std::filesystem::path lp = c.text(lf, "limits_file");
    if (lp.is_relative()) lp = std::filesystem::path(path).parent_path() / lp;
    if (!std::filesystem::exists(lp)) c.fail(lf, "limits_file: cannot open " + lp.string());
    const YAML::Node lroot = load_yaml_file(lp.string());
    const Ctx lc{lp.string()};
    if (!lroot.IsMap() || !lroot["limits"])
      throw ProfileError(lp.string() + ":1: expected 'limits:' with a list");
    lc.keys(lroot, "limits file", {"limits"});
    parse_limits(lc, lroot["limits"], p);
  }
  return p;
}
}  // namespace

Profile load_profile(const std::string& path) {
  return yaml_errors_named(path, [&] { return parse_profile_file(path); });
}

std::vector<std::string> limit_violations(const Profile& p, const turntable::TableLimits& limits) {
  std::vector<std::string> found;
  for (size_t i = 0; i < p.steps.size(); ++i) {
    const Step& s = p.steps[i];
    auto where = [&] {
      return p.file + ":" + std::to_string(s.line) + ": step " + std::to_string(i + 1) +
             (s.label.empty() ? "" : " (" + s.label + ")") + ": ";
    };
    if (s.kind == Step::Kind::kMove) {
      for (int a = 0; a < 3; ++a) {
        turntable::AxisCommand cmd;
        cmd.command = turntable::Command::kMove;
        cmd.target_deg = s.target_deg[a];
        cmd.rate_dps = s.rate_dps;
        cmd.accel_dps2 = s.accel_dps2;
        if (auto v = turntable::check_command(limits[a], a, cmd))
          found.push_back(where() + v->message);
      }
    } else if (s.kind == Step::Kind::kRate) {
      turntable::AxisCommand cmd;
      cmd.command = turntable::Command::kRate;
      cmd.rate_dps = s.rate_dps;
      cmd.accel_dps2 = s.accel_dps2;
      if (auto v = turntable::check_command(limits[s.axis], s.axis, cmd))
        found.push_back(where() + v->message);
    } else if (s.kind == Step::Kind::kSine) {
      turntable::AxisCommand cmd;
      cmd.command = turntable::Command::kSine;
      cmd.target_deg = s.offset_deg;
      cmd.amplitude_deg = s.amplitude_deg;
      cmd.frequency_hz = s.frequency_hz;
      if (auto v = turntable::check_command(limits[s.axis], s.axis, cmd))
        found.push_back(where() + v->message);
    }
  }
  return found;
}

void check_against_limits(const Profile& p, const turntable::TableLimits& limits) {
  if (const auto v = limit_violations(p, limits); !v.empty()) throw ProfileError(v.front());
}

}  // namespace hilbench::bench
