#pragma once
// One connection to a results database: an SQLite file or a PostgreSQL server (libpq), behind the
// same few calls so every query of the records is written once. Parameters are $1, $2, ... in both
// (given to SQLite as ?1, ?2, ...); DDL differs only where the two must (record ids).
#include <cstdint>
#include <functional>
#include <memory>
#include <optional>
#include <stdexcept>
#include <string>
#include <variant>
#include <vector>
#include "hilbench/core/error.hpp"

namespace hilbench::records {

/// A parameter: NULL, an integer, a real or a text.
using Value = std::variant<std::monostate, int64_t, double, std::string>;
/// A number that may be absent (a measurement without a value, a one-sided limit).
Value maybe(const std::optional<double>& v);

/// The database could not be reached or used: the record of a run goes to the outbox instead
/// (a server down, a file locked past the wait, a connection lost in the middle).
class Unreachable : public Error {
 public:
  using Error::Error;
};

/// One result row; columns by position.
class Row {
 public:
  virtual ~Row() = default;
  virtual bool null(int col) const = 0;
  virtual std::string text(int col) const = 0;
  virtual double real(int col) const;  // NULL: 0
  virtual int64_t integer(int col) const;
  std::optional<double> maybe_real(int col) const;
};

class Connection {
 public:
  virtual ~Connection() = default;
  /// "sqlite" or "postgresql".
  virtual std::string kind() const = 0;
  /// What to show a user: the file, or the URI without its password.
  virtual std::string where() const = 0;
  /// Runs statements without parameters (several, separated by ';').
  virtual void exec(const std::string& sql) = 0;
  /// Runs one statement; `each` is called for every row, in order.
  virtual void query(const std::string& sql, const std::vector<Value>& params,
                     const std::function<void(const Row&)>& each = {}) = 0;
  virtual bool has_table(const std::string& name) = 0;
  /// A transaction that holds the write lock from its start (SQLite: BEGIN IMMEDIATE).
  virtual void begin_write() = 0;
  void commit() { exec("COMMIT"); }
  void rollback() noexcept;
  /// The column definition of an auto-numbered primary key.
  virtual std::string id_column() const = 0;
  /// Appended to a text comparison so ISO times compare byte by byte on any server locale.
  virtual std::string bytewise() const = 0;
};

/// True for "postgresql://..." and "postgres://..." (libpq's URI forms).
bool is_postgres_uri(const std::string& where);
/// The URI or path as it may be shown or stored: without a password (libpq finds it again in
/// PGPASSFILE or ~/.pgpass).
std::string redacted(const std::string& where);

/// Opens `where` (a file path, or a postgresql:// URI). Throws Unreachable when the server or file
/// cannot be reached now, std::runtime_error when `where` itself is wrong.
std::unique_ptr<Connection> connect(const std::string& where);

/// "$k": the k-th parameter of a statement.
std::string placeholder(size_t k);

/// A database locked by another process is waited for (up to 5 minutes, said on stderr every
/// 10 s), a PostgreSQL reply up to its statement timeout and a little more; this
/// (async-signal-safe, from a signal handler) makes a wait under way give up at once.
void stop_database_waits() noexcept;

/// The single value of a one-row, one-column query (empty when no row).
std::optional<std::string> scalar(Connection& c, const std::string& sql,
                                  const std::vector<Value>& params = {});

}  // namespace hilbench::records
