#include "hilbench/records/database.hpp"
#include "hilbench/core/error.hpp"

#include <cstdio>
#include <cstdlib>
#include <regex>

#include "backends.hpp"

namespace hilbench::records {

Value maybe(const std::optional<double>& v) {
  return v ? Value(*v) : Value(std::monostate{});
}

double Row::real(int col) const {
  return null(col) ? 0.0 : std::strtod(text(col).c_str(), nullptr);
}

int64_t Row::integer(int col) const {
  return null(col) ? 0 : std::strtoll(text(col).c_str(), nullptr, 10);
}

std::optional<double> Row::maybe_real(int col) const {
  if (null(col)) return std::nullopt;
  return real(col);
}

void Connection::rollback() noexcept {
  try {
    exec("ROLLBACK");
  } catch (...) {  // nothing to roll back, or the connection is gone: nothing was committed
  }
}

std::string placeholder(size_t k) {
  char b[24];
  std::snprintf(b, sizeof b, "$%zu", k);
  return b;
}

bool is_postgres_uri(const std::string& where) {
  return where.rfind("postgresql://", 0) == 0 || where.rfind("postgres://", 0) == 0;
}

std::string redacted(const std::string& where) {
  if (!is_postgres_uri(where)) return where;
  static const std::regex user_password(R"(^(postgres(?:ql)?://[^:/@?]*):[^@/?]*@)");
  static const std::regex password_param(R"(([?&])password=[^&]*&?)");
  std::string s = std::regex_replace(where, user_password, "$1@");
  s = std::regex_replace(s, password_param, "$1");
  while (!s.empty() && (s.back() == '&' || s.back() == '?')) s.pop_back();
  return s;
}

std::unique_ptr<Connection> connect(const std::string& where) {
  if (where.empty()) throw Error("no results database given");
  return is_postgres_uri(where) ? open_postgres(where) : open_sqlite(where);
}

std::optional<std::string> scalar(Connection& c, const std::string& sql,
                                  const std::vector<Value>& params) {
  std::optional<std::string> v;
  c.query(sql, params, [&](const Row& r) {
    if (!v) v = r.null(0) ? std::string() : r.text(0);
  });
  return v;
}

}  // namespace hilbench::records
