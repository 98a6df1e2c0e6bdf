// The SQLite backend: one file, WAL mode; another writer's lock is waited for (a second station
// process, a tool) and a damaged file is named with what integrity_check says, never rewritten.
#include <sqlite3.h>

#include <atomic>
#include <cctype>
#include <chrono>
#include <cstdio>
#include <thread>

#include "backends.hpp"
#include "hilbench/core/error.hpp"

namespace hilbench::records {

namespace {

std::atomic<int> g_stop_signals{0};  // signals so far: one during a wait ends that wait
constexpr double kLockWait_s = 300;

// "$k" -> "?": SQLite reads "$k" as a name and even "?k" is kept in a list searched for each new
// one (a statement of 900 parameters took 0.1 s to prepare). Where the parameters come in order,
// each once (the multi-row inserts), they become anonymous "?"; elsewhere "?k".
std::string numbered_parameters(const std::string& sql) {
  std::string out;
  out.reserve(sql.size());
  bool quoted = false, in_order = true;
  size_t next = 1;
  for (size_t i = 0; i < sql.size(); ++i) {
    if (sql[i] == '\'') quoted = !quoted;
    if (quoted || sql[i] != '$' || i + 1 == sql.size() ||
        !std::isdigit(static_cast<unsigned char>(sql[i + 1]))) {
      out += sql[i];
      continue;
    }
    size_t end = i + 1;
    while (end < sql.size() && std::isdigit(static_cast<unsigned char>(sql[end]))) ++end;
    in_order = in_order && std::stoul(sql.substr(i + 1, end - i - 1)) == next++;
    out += '?';
    out.append(sql, i + 1, end - i - 1);
    i = end - 1;
  }
  if (!in_order) return out;
  std::string anonymous;  // the same without the numbers
  anonymous.reserve(out.size());
  quoted = false;
  for (size_t i = 0; i < out.size(); ++i) {
    if (out[i] == '\'') quoted = !quoted;
    anonymous += out[i];
    if (!quoted && out[i] == '?')
      while (i + 1 < out.size() && std::isdigit(static_cast<unsigned char>(out[i + 1]))) ++i;
  }
  return anonymous;
}

class SqliteRow final : public Row {
 public:
  explicit SqliteRow(sqlite3_stmt* s) : s_(s) {}
  bool null(int col) const override { return sqlite3_column_type(s_, col) == SQLITE_NULL; }
  std::string text(int col) const override {
    const auto* t = sqlite3_column_text(s_, col);
    return t ? std::string(reinterpret_cast<const char*>(t),
                           static_cast<size_t>(sqlite3_column_bytes(s_, col)))
             : std::string();
  }
  // As stored: text would round a double to 15 digits.
  double real(int col) const override { return sqlite3_column_double(s_, col); }
  int64_t integer(int col) const override { return sqlite3_column_int64(s_, col); }

 private:
  sqlite3_stmt* s_;
};

class Sqlite final : public Connection {
 public:
  explicit Sqlite(std::string path) : path_(std::move(path)) {
    if (sqlite3_open_v2(path_.c_str(), &db_, SQLITE_OPEN_READWRITE | SQLITE_OPEN_CREATE, nullptr) !=
        SQLITE_OK) {
      const std::string e = db_ ? sqlite3_errmsg(db_) : "out of memory";
      sqlite3_close(db_);
      throw Unreachable(path_ + ": cannot open: " + e);
    }
    sqlite3_busy_handler(db_, &Sqlite::on_busy, this);
    try {
      exec("PRAGMA foreign_keys = ON");
      // WAL needs writing the file's header: a read-only or damaged file says so here.
      exec("PRAGMA journal_mode = WAL");
    } catch (...) {
      sqlite3_close(db_);  // no destructor runs for a constructor that throws
      throw;
    }
  }
  ~Sqlite() override { sqlite3_close(db_); }

  std::string kind() const override { return "sqlite"; }
  std::string where() const override { return path_; }

  void exec(const std::string& sql) override {
    char* err = nullptr;
    const int rc = sqlite3_exec(db_, sql.c_str(), nullptr, nullptr, &err);
    const std::string e = err ? err : "";
    sqlite3_free(err);
    if (rc != SQLITE_OK) fail(rc, e);
  }

  void query(const std::string& sql, const std::vector<Value>& params,
             const std::function<void(const Row&)>& each) override {
    sqlite3_stmt* s = nullptr;
    const std::string numbered = numbered_parameters(sql);
    if (const int rc = sqlite3_prepare_v2(db_, numbered.c_str(), -1, &s, nullptr); rc != SQLITE_OK)
      fail(rc, sqlite3_errmsg(db_));
    struct Finalize {
      sqlite3_stmt* s;
      ~Finalize() { sqlite3_finalize(s); }
    } fin{s};
    for (size_t i = 0; i < params.size(); ++i) {
      const int at = static_cast<int>(i + 1);
      if (at > sqlite3_bind_parameter_count(s)) break;  // parameters the statement does not use
      std::visit(
          [&](const auto& v) {
            using T = std::decay_t<decltype(v)>;
            if constexpr (std::is_same_v<T, std::monostate>)
              sqlite3_bind_null(s, at);
            else if constexpr (std::is_same_v<T, int64_t>)
              sqlite3_bind_int64(s, at, v);
            else if constexpr (std::is_same_v<T, double>)
              sqlite3_bind_double(s, at, v);
            else
              sqlite3_bind_text(s, at, v.data(), static_cast<int>(v.size()), SQLITE_TRANSIENT);
          },
          params[i]);
    }
    const SqliteRow row(s);
    for (;;) {
      const int rc = sqlite3_step(s);
      if (rc == SQLITE_DONE) break;
      if (rc != SQLITE_ROW) fail(rc, sqlite3_errmsg(db_));
      if (each) each(row);
    }
  }

  bool has_table(const std::string& name) override {
    return scalar(*this, "SELECT 1 FROM sqlite_master WHERE type = 'table' AND name = $1", {name})
        .has_value();
  }
  void begin_write() override { exec("BEGIN IMMEDIATE"); }
  std::string id_column() const override { return "INTEGER PRIMARY KEY"; }
  std::string bytewise() const override { return ""; }  // SQLite compares text bytewise

 private:
  // Another process writing holds the lock: wait for it, saying so every 10 s, for up to
  // kLockWait_s; a stop signal gives up at once.
  static int on_busy(void* self, int attempt) {
    auto& d = *static_cast<Sqlite*>(self);
    const auto now = std::chrono::steady_clock::now();
    if (attempt == 0) d.busy_since_ = now, d.next_note_s_ = 2, d.signals_at_start_ = g_stop_signals;
    const double waited_s = std::chrono::duration<double>(now - d.busy_since_).count();
    d.stopped_ = g_stop_signals != d.signals_at_start_;
    if (d.stopped_ || waited_s > kLockWait_s) return 0;
    if (waited_s >= d.next_note_s_) {
      std::fprintf(stderr, "hilbench: %s is locked by another process: waiting (%.0f s of %.0f)\n",
                   d.path_.c_str(), waited_s, kLockWait_s);
      d.next_note_s_ += 10;
    }
    std::this_thread::sleep_for(std::chrono::milliseconds(20));
    return 1;
  }

  [[noreturn]] void fail(int rc, const std::string& what) {
    const int primary = rc & 0xff;
    if (primary == SQLITE_CORRUPT || primary == SQLITE_NOTADB)
      throw Unreachable(path_ + ": damaged database (" + what + "; integrity_check: " +
                        integrity() + "): nothing was written to it; keep the file for recovery " +
                        "(sqlite3 " + path_ + " .recover) and give --db another file");
    if (primary == SQLITE_BUSY || primary == SQLITE_LOCKED)
      throw Unreachable(path_ + ": locked by another process" +
                        (stopped_
                             ? std::string("; the wait given up at a stop signal")
                             : " past " + std::to_string(static_cast<int>(kLockWait_s)) + " s") +
                        ": " + what);
    if (primary == SQLITE_CANTOPEN || primary == SQLITE_IOERR || primary == SQLITE_FULL ||
        primary == SQLITE_READONLY || primary == SQLITE_PERM)
      throw Unreachable(path_ + ": " + what);
    throw Error(path_ + ": " + what);
  }

  // What integrity_check says of the file, first lines (it may itself fail on a file that is no
  // database at all).
  std::string integrity() {
    sqlite3_stmt* s = nullptr;
    if (sqlite3_prepare_v2(db_, "PRAGMA integrity_check(3)", -1, &s, nullptr) != SQLITE_OK) {
      const std::string e = sqlite3_errmsg(db_);
      sqlite3_finalize(s);
      return e;
    }
    std::string out;
    int rc;
    while ((rc = sqlite3_step(s)) == SQLITE_ROW) {
      const auto* t = sqlite3_column_text(s, 0);
      out += (out.empty() ? "" : "; ") + std::string(t ? reinterpret_cast<const char*>(t) : "");
    }
    if (rc != SQLITE_DONE && out.empty()) out = sqlite3_errmsg(db_);
    sqlite3_finalize(s);
    return out;
  }

  std::string path_;
  sqlite3* db_ = nullptr;
  std::chrono::steady_clock::time_point busy_since_;
  double next_note_s_ = 0;
  int signals_at_start_ = 0;
  bool stopped_ = false;
};

}  // namespace

void stop_database_waits() noexcept {
  ++g_stop_signals;
}

int stop_signals_so_far() noexcept {
  return g_stop_signals;
}

std::unique_ptr<Connection> open_sqlite(const std::string& path) {
  return std::make_unique<Sqlite>(path);
}

}  // namespace hilbench::records
