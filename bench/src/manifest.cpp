#include "manifest.hpp"

namespace hilbench::bench {
namespace {

nlohmann::json capture_json(const Manifest::Capture& c) {
  nlohmann::json j = {{"file", c.file}, {"bytes", c.bytes}};
  if (c.stream_start_offset) j["stream_start_offset"] = *c.stream_start_offset;
  return j;
}

const Manifest::Unit* the_one_unit(const Manifest& m) {
  return m.units && m.units->size() == 1 ? &m.units->front() : nullptr;
}

}  // namespace

nlohmann::json Manifest::Unit::to_json() const {
  nlohmann::json j = {{"serial", serial}, {"model", model}, {"dir", dir}, {"rate_hz", rate_hz}};
  if (line_device_id) j["line"] = {{"device_id", *line_device_id}, {"polled", true}};
  if (raw) j["raw"] = capture_json(*raw);
  if (!counts.is_null()) j["counts"] = counts;
  if (!failure.empty()) j["failure"] = failure;
  return j;
}

nlohmann::json Manifest::counts_json() const {
  nlohmann::json c = counts;
  if (const Unit* u = the_one_unit(*this); u && !c.is_null() && !u->counts.is_null())
    c.update(u->counts);
  return c;
}

nlohmann::json Manifest::to_json() const {
  const Unit* one = the_one_unit(*this);
  nlohmann::json j = {
      {"run_uuid", run_uuid},
      {"schema_version", schema_version},
      {"hilbench_version", code_version},
      {"code_version", code_version},
      {"profile", {{"file", profile_file}, {"name", profile_name}, {"sha256", profile_sha256}}},
      {"mode", simulated ? "simulated" : "hardware"},
      {"seed", seed},
      {"unit", one ? one->serial : unit},
      {"station", station},
      {"operator", operator_name},
      {"host", host},
      {"csv_compression", gzip ? "gzip" : "none"},
      {"outcome", outcome},
  };
  if (reason) j["reason"] = *reason;
  if (!verify_with.empty()) j["verify_with"] = verify_with;
  if (!station_config.empty()) j["station_config"] = station_config;
  if (sim_config) j["sim_config"] = *sim_config;
  if (!table_config.empty()) j["table_config"] = table_config;
  if (gnss_truth_ned_mps) {
    const auto& v = *gnss_truth_ned_mps;
    j["gnss_truth"] = {{"vn_mps", v[0]}, {"ve_mps", v[1]}, {"vd_mps", v[2]}};
  }
  if (!clock.is_null()) j["clock"] = clock;
  if (units) {
    nlohmann::json list = nlohmann::json::array();
    for (const auto& u : *units) list.push_back(u.to_json());
    j["units"] = std::move(list);
    if (one) j[mag_model] = {{"format", mag_format}, {"rate_hz", mag_rate_hz}};
  }
  if (!fixture_id.empty()) j["fixture_id"] = fixture_id;
  if (gnss)
    j[gnss_model] = {{"rate_hz", gnss->rate_hz}, {"baud", gnss->baud}, {"output", gnss->output}};
  if (gnss_raw) {
    j["raw"] = {{gnss_model, capture_json(*gnss_raw)},
                {"table_polls", {{"file", "raw/table_polls.csv"}}}};
    if (one && one->raw) j["raw"][mag_model] = capture_json(*one->raw);
  }
  if (simulated_seconds) j["simulated_seconds"] = *simulated_seconds;
  if (!counts.is_null()) j["counts"] = counts_json();
  return j;
}

}  // namespace hilbench::bench
