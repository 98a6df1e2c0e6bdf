// The PostgreSQL backend (libpq). Credentials come from where libpq looks for them (PGPASSFILE,
// ~/.pgpass, a service file, PG* variables); hilbench never prints or stores a password.
#include <dlfcn.h>
#include <libpq-fe.h>
#include <poll.h>

#include <algorithm>
#include <cerrno>
#include <chrono>
#include <cstdio>
#include <cstdlib>
#include <cstring>

#include "backends.hpp"
#include "hilbench/core/error.hpp"

namespace hilbench::records {

namespace {

// libpq, opened when a PostgreSQL URI is first used: a command that never talks to a server loads
// none of it (it brings ~20 libraries: Kerberos, LDAP, SASL, GnuTLS), as the plots load VTK only
// when they draw.
// clang-format off
#define HILBENCH_PQ_ALL(X)                                                       \
  X(PQclear) X(PQconnectdbParams) X(PQconninfo) X(PQconninfoFree)                \
  X(PQconninfoParse) X(PQconsumeInput) X(PQerrorMessage) X(PQfinish) X(PQflush)  \
  X(PQfreemem) X(PQgetResult) X(PQgetisnull) X(PQgetlength) X(PQgetvalue)        \
  X(PQisBusy) X(PQntuples) X(PQresultErrorField) X(PQresultErrorMessage)         \
  X(PQresultStatus) X(PQsendQuery) X(PQsendQueryParams) X(PQsetnonblocking)      \
  X(PQsocket) X(PQstatus)
// clang-format on
struct LibPq {
#define HILBENCH_PQ(name) decltype(&::name) name = nullptr;
  HILBENCH_PQ_ALL(HILBENCH_PQ)
#undef HILBENCH_PQ
};

const LibPq& pq() {
  static const LibPq lib = [] {
    void* h = ::dlopen("libpq.so.5", RTLD_NOW | RTLD_LOCAL);  // never closed
    if (!h)
      throw Error(std::string("PostgreSQL's client library is not installed (") + ::dlerror() +
                  "; Debian package libpq5)");
    LibPq l;
#define HILBENCH_PQ(name)                                          \
  l.name = reinterpret_cast<decltype(&::name)>(::dlsym(h, #name)); \
  if (!l.name) throw Error("libpq.so.5 has no " #name);
    HILBENCH_PQ_ALL(HILBENCH_PQ)
#undef HILBENCH_PQ
    return l;
  }();
  return lib;
}

std::string first_line(const char* msg) {
  std::string s = msg ? msg : "";
  while (!s.empty() && (s.back() == '\n' || s.back() == ' ')) s.pop_back();
  if (const auto nl = s.find('\n'); nl != std::string::npos) s = s.substr(0, nl);
  return s;
}

class PgRow final : public Row {
 public:
  PgRow(const PGresult* r, int row) : r_(r), row_(row) {}
  bool null(int col) const override { return pq().PQgetisnull(r_, row_, col) != 0; }
  std::string text(int col) const override {
    return std::string(pq().PQgetvalue(r_, row_, col),
                       static_cast<size_t>(pq().PQgetlength(r_, row_, col)));
  }

 private:
  const PGresult* r_;
  int row_;
};

struct Result {
  PGresult* r;
  ~Result() { pq().PQclear(r); }
};

class Postgres final : public Connection {
 public:
  explicit Postgres(const std::string& uri) : shown_(redacted(uri)) {
    char* err = nullptr;
    PQconninfoOption* parsed = pq().PQconninfoParse(uri.c_str(), &err);
    if (!parsed) {
      const std::string e = first_line(err);
      pq().PQfreemem(err);
      throw Error(shown_ + ": not a PostgreSQL URI (" + e +
                  "): write postgresql://[user@]host[:port]/dbname or "
                  "postgresql:///dbname?host=/socket/dir");
    }
    pq().PQconninfoFree(parsed);
    // connect_timeout first: the URI's own value, if it has one, comes later and wins.
    const char* keys[] = {"connect_timeout", "application_name", "dbname", nullptr};
    const char* values[] = {"10", "hilbench", uri.c_str(), nullptr};
    conn_ = pq().PQconnectdbParams(keys, values, 1);
    if (!conn_ || pq().PQstatus(conn_) != CONNECTION_OK) {
      const std::string e = first_line(conn_ ? pq().PQerrorMessage(conn_) : "out of memory");
      pq().PQfinish(conn_);
      conn_ = nullptr;
      throw Unreachable(shown_ + ": cannot connect: " + e +
                        " (check that the server runs and accepts connections there: pg_isready " +
                        "-d '" + shown_ + "'; that the user and database exist; a password goes " +
                        "in PGPASSFILE or ~/.pgpass, never in the URI)");
    }
    try {
      setup_session();
    } catch (...) {
      pq().PQfinish(conn_);  // no destructor runs for a constructor that throws
      throw;
    }
  }
  ~Postgres() override { pq().PQfinish(conn_); }

 private:
  void setup_session() {
    pq().PQsetnonblocking(conn_, 1);
    // Until the server said its statement timeout, a reply may take as long as connecting may: a
    // server that accepted the connection and then answers nothing is hung.
    reply_wait_s_ = connect_timeout_s();
    exec("SET client_min_messages = warning");
    // A lock another station holds, or a server too busy to finish, is given up after as long as
    // SQLite's lock wait, and the record waits in the outbox; the URI's own
    // options=-c statement_timeout=... wins.
    auto timeout_ms =
        scalar(*this, "SELECT setting FROM pg_settings WHERE name = 'statement_timeout'");
    if (timeout_ms == "0") {
      exec("SET statement_timeout = '300s'");
      timeout_ms = "300000";
    }
    // The server ends a statement at its timeout; one that has not answered some time after it
    // (a host frozen, a network gone quiet) will not.
    const double timeout_s = std::max(std::atof(timeout_ms.value_or("0").c_str()) / 1000.0, 0.1);
    reply_wait_s_ = timeout_s + std::min(timeout_s, 30.0);
  }

 public:
  std::string kind() const override { return "postgresql"; }
  std::string where() const override { return shown_; }

  void exec(const std::string& sql) override {
    alive();
    Result r{wait_result(pq().PQsendQuery(conn_, sql.c_str()) == 1)};
    check(r.r);
  }

  void query(const std::string& sql, const std::vector<Value>& params,
             const std::function<void(const Row&)>& each) override {
    std::vector<std::string> texts(params.size());
    std::vector<const char*> ptrs(params.size(), nullptr);
    for (size_t i = 0; i < params.size(); ++i) {
      std::visit(
          [&](const auto& v) {
            using T = std::decay_t<decltype(v)>;
            if constexpr (std::is_same_v<T, int64_t>) {
              texts[i] = std::to_string(v);
            } else if constexpr (std::is_same_v<T, double>) {
              char b[32];
              std::snprintf(b, sizeof b, "%.17g", v);
              texts[i] = b;
            } else if constexpr (std::is_same_v<T, std::string>) {
              texts[i] = v;
            }
            if constexpr (!std::is_same_v<T, std::monostate>) ptrs[i] = texts[i].c_str();
          },
          params[i]);
    }
    alive();
    Result r{wait_result(pq().PQsendQueryParams(conn_, sql.c_str(), static_cast<int>(params.size()),
                                                nullptr, ptrs.data(), nullptr, nullptr, 0) == 1)};
    check(r.r);
    if (!each) return;
    const int n = pq().PQntuples(r.r);
    for (int i = 0; i < n; ++i) each(PgRow(r.r, i));
  }

  bool has_table(const std::string& name) override {
    const auto v = scalar(*this, "SELECT to_regclass($1)::text", {name});
    return v.has_value() && !v->empty();
  }
  void begin_write() override { exec("BEGIN"); }
  std::string id_column() const override {
    return "BIGINT GENERATED BY DEFAULT AS IDENTITY PRIMARY KEY";
  }
  std::string bytewise() const override { return " COLLATE \"C\""; }

 private:
  double connect_timeout_s() const {
    double s = 10;
    if (PQconninfoOption* o = pq().PQconninfo(conn_)) {
      for (PQconninfoOption* k = o; k->keyword; ++k)
        if (std::strcmp(k->keyword, "connect_timeout") == 0 && k->val && std::atof(k->val) > 0)
          s = std::atof(k->val);
      pq().PQconninfoFree(o);
    }
    return s;
  }

  // A connection given up on (no reply in time) is not used again: its server may answer the
  // abandoned statement whenever it wakes.
  void alive() const {
    if (!dead_.empty()) throw Unreachable(shown_ + ": " + dead_);
  }

  // Waits until the socket is ready or gives up: the reply deadline passed, or a stop signal.
  void wait_socket(short events, std::chrono::steady_clock::time_point deadline, int signals) {
    for (;;) {
      if (stop_signals_so_far() != signals) {
        dead_ = "the wait for the server given up at a stop signal";
        throw Unreachable(shown_ + ": " + dead_);
      }
      const auto left = deadline - std::chrono::steady_clock::now();
      if (left <= std::chrono::steady_clock::duration::zero()) {
        char b[160];
        std::snprintf(b, sizeof b, "no reply in %.0f s: the server or the network to it is hung",
                      reply_wait_s_);
        dead_ = b;
        throw Unreachable(shown_ + ": " + dead_);
      }
      // In slices: a stop signal is seen within 0.1 s.
      const auto ms = std::min<long long>(
          100, std::chrono::duration_cast<std::chrono::milliseconds>(left).count() + 1);
      pollfd p{pq().PQsocket(conn_), events, 0};
      const int n = ::poll(&p, 1, static_cast<int>(ms));
      if (n > 0) return;
      if (n < 0 && errno != EINTR) return;  // PQconsumeInput says what is wrong
    }
  }

  // The reply to the statement just sent: its first error, else its last result. Nothing waits
  // past the reply deadline (libpq's own calls wait forever on a silent server).
  PGresult* wait_result(bool sent) {
    if (!sent) return nullptr;
    const auto deadline = std::chrono::steady_clock::now() +
                          std::chrono::duration_cast<std::chrono::steady_clock::duration>(
                              std::chrono::duration<double>(reply_wait_s_));
    const int signals = stop_signals_so_far();
    for (int f; (f = pq().PQflush(conn_)) != 0;) {
      if (f < 0) return nullptr;
      wait_socket(POLLOUT | POLLIN, deadline, signals);
      if (!pq().PQconsumeInput(conn_)) return nullptr;
    }
    PGresult *error = nullptr, *last = nullptr;
    for (;;) {
      while (pq().PQisBusy(conn_)) {
        wait_socket(POLLIN, deadline, signals);
        if (!pq().PQconsumeInput(conn_)) break;
      }
      PGresult* r = pq().PQgetResult(conn_);
      if (!r) break;
      const auto st = pq().PQresultStatus(r);
      if (st != PGRES_COMMAND_OK && st != PGRES_TUPLES_OK && !error) {
        error = r;
      } else {
        pq().PQclear(last);
        last = r;
      }
      if (pq().PQstatus(conn_) != CONNECTION_OK) break;
    }
    if (error) {
      pq().PQclear(last);
      return error;
    }
    return last;
  }

  void check(const PGresult* r) {
    const auto st = r ? pq().PQresultStatus(r) : PGRES_FATAL_ERROR;
    if (st == PGRES_COMMAND_OK || st == PGRES_TUPLES_OK) return;
    const std::string e = first_line(r ? pq().PQresultErrorMessage(r) : pq().PQerrorMessage(conn_));
    // A connection that broke mid-way (server stopped, network gone) is "try later".
    if (pq().PQstatus(conn_) != CONNECTION_OK)
      throw Unreachable(shown_ + ": connection lost: " + e);
    const char* state = r ? pq().PQresultErrorField(r, PG_DIAG_SQLSTATE) : nullptr;
    // 57P01..57P03: the server shutting down or not yet accepting; 08xxx: connection exceptions;
    // 57014 a statement timed out (a lock held past it), 55P03 a lock not granted, 40001/40P01 a
    // transaction another one beat: each is "try later".
    if (state && (std::strncmp(state, "57P", 3) == 0 || std::strncmp(state, "08", 2) == 0 ||
                  std::strcmp(state, "57014") == 0 || std::strcmp(state, "55P03") == 0 ||
                  std::strcmp(state, "40001") == 0 || std::strcmp(state, "40P01") == 0))
      throw Unreachable(shown_ + ": " + e);
    throw Error(shown_ + ": " + e);
  }

  std::string shown_;
  PGconn* conn_ = nullptr;
  double reply_wait_s_ = 10;
  std::string dead_;  // why the connection was given up on
};

}  // namespace

std::unique_ptr<Connection> open_postgres(const std::string& uri) {
  return std::make_unique<Postgres>(uri);
}

}  // namespace hilbench::records
