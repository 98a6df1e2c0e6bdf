#include "hilbench/records/outbox.hpp"
#include "hilbench/core/error.hpp"
#include "hilbench/core/io.hpp"

#include <fcntl.h>
#include <unistd.h>

#include <algorithm>
#include <cerrno>
#include <cstdlib>
#include <cstring>
#include <filesystem>
#include <fstream>
#include <sstream>

namespace hilbench::records {

namespace fs = std::filesystem;
using nlohmann::json;

namespace {

struct Entry {
  fs::path file;
  RunRecord record;
};

}  // namespace

std::string data_dir() {
  if (const char* x = std::getenv("XDG_DATA_HOME"); x && *x == '/')
    return (fs::path(x) / "hilbench").string();
  const char* home = std::getenv("HOME");
  return (fs::path(home && *home ? home : "/tmp") / ".local/share/hilbench").string();
}

std::string default_database() {
  return (fs::path(data_dir()) / "hilbench.db").string();
}

std::string default_simulated_database() {
  return (fs::path(data_dir()) / "simulated.db").string();
}

std::string outbox_dir() {
  if (const char* o = std::getenv("HILBENCH_OUTBOX"); o && *o) return o;
  return (fs::path(data_dir()) / "outbox").string();
}

std::string target_name(const std::string& where) {
  return is_postgres_uri(where) ? redacted(where) : fs::absolute(where).lexically_normal().string();
}

std::string spool(const std::string& outbox, const std::string& where, const RunRecord& r) {
  fs::create_directories(outbox);
  const fs::path file = fs::path(outbox) / (r.run_uuid + ".json");
  core::write_file(file.string(),
                   json{{"target", target_name(where)}, {"record", to_json(r)}}.dump() + "\n",
                   /*durable=*/true);
  return file.string();
}

OutboxDepth outbox_depth(const std::string& outbox, const std::string& where) {
  OutboxDepth d;
  const std::string target = target_name(where);
  std::error_code ec;
  for (const auto& e : fs::directory_iterator(outbox, ec)) {
    if (!e.is_regular_file() || e.path().extension() != ".json") continue;
    try {
      std::ifstream in(e.path());
      (json::parse(in).value("target", "") == target ? d.mine : d.others) += 1;
    } catch (const std::exception&) {
      ++d.others;
    }
  }
  return d;
}

SyncReport sync(const std::string& outbox, const std::string& where, bool any_target,
                size_t batch) {
  SyncReport rep;
  if (!fs::is_directory(outbox)) return rep;
  const std::string target = target_name(where);
  std::vector<fs::path> files;
  for (const auto& e : fs::directory_iterator(outbox))
    if (e.is_regular_file() && e.path().extension() == ".json") files.push_back(e.path());
  std::sort(files.begin(), files.end());
  std::vector<Entry> mine;
  for (const auto& f : files) {
    try {
      std::ifstream in(f);
      std::stringstream ss;
      ss << in.rdbuf();
      const json j = json::parse(ss.str());
      if (!any_target && j.value("target", "") != target) {
        ++rep.waiting;
        continue;
      }
      mine.push_back({f, run_record_from_json(j.at("record"))});
    } catch (const std::exception& e) {
      rep.unreadable.push_back(f.string() + ": " + e.what());
    }
  }
  if (mine.empty()) return rep;
  try {
    Store store(where);
    for (size_t at = 0; at < mine.size(); at += batch) {
      const size_t end = std::min(at + batch, mine.size());
      std::vector<RunRecord> runs;
      for (size_t i = at; i < end; ++i) runs.push_back(mine[i].record);
      const auto ids = store.put(runs);
      // Committed: only now do the files go.
      for (size_t i = at; i < end; ++i) {
        (ids[i - at].empty() ? rep.already : rep.stored) += 1;
        std::error_code ec;
        fs::remove(mine[i].file, ec);
      }
    }
  } catch (const std::exception& e) {
    rep.error = e.what();
    for (const auto& m : mine) rep.waiting += fs::exists(m.file) ? 1 : 0;
  }
  return rep;
}

Recorded record_or_spool(const std::string& where, const RunRecord& r, const std::string& outbox) {
  Recorded out;
  try {
    Store store(where);
    const auto ids = store.put({r});
    out.row_ids = ids.front();
  } catch (const std::exception& e) {
    // Whatever the reason (a server down, a lock held too long, a damaged file, a schema from a
    // newer hilbench), the record is kept for `hilbench sync`.
    out.why = e.what();
    out.spooled = spool(outbox, where, r);
    return out;
  }
  out.drained = sync(outbox, where);
  return out;
}

}  // namespace hilbench::records
