#include "hilbench/core/csv.hpp"

#include <cerrno>
#include <filesystem>

#include "hilbench/core/io.hpp"

#include <charconv>
#include <cmath>
#include <cstdio>
#include <cstring>
#include <stdexcept>
#include <string_view>

namespace hilbench::core {

namespace {
// A cell without its surrounding spaces and carriage return.
std::string_view trimmed(std::string_view c) {
  while (!c.empty() && (c.back() == '\r' || c.back() == ' ')) c.remove_suffix(1);
  while (!c.empty() && c.front() == ' ') c.remove_prefix(1);
  return c;
}
// Calls f(index, cell) for each comma-separated cell of line, trimmed; returns the count.
template <typename F>
size_t for_each_cell(std::string_view line, F&& f) {
  size_t n = 0;
  for (size_t b = 0;; ++n) {
    const size_t e = line.find(',', b);
    f(n, trimmed(line.substr(b, e == std::string_view::npos ? line.npos : e - b)));
    if (e == std::string_view::npos) return n + 1;
    b = e + 1;
  }
}
}  // namespace

std::vector<std::string> split_cells(std::string_view line) {
  std::vector<std::string> out;
  for_each_cell(line, [&](size_t, std::string_view c) { out.emplace_back(c); });
  return out;
}

size_t Table::column(const std::string& name) const {
  for (size_t i = 0; i < columns.size(); ++i)
    if (columns[i] == name) return i;
  std::string have;
  for (const auto& c : columns) have += (have.empty() ? "" : ", ") + c;
  throw std::runtime_error("no column '" + name + "' (columns: " + have + ")");
}

bool Table::has(const std::string& name) const {
  for (const auto& c : columns)
    if (c == name) return true;
  return false;
}

std::string Table::first_of(const std::vector<std::string>& names) const {
  for (const auto& n : names)
    if (has(n)) return n;
  std::string want, have;
  for (const auto& n : names) want += (want.empty() ? "'" : " or '") + n + "'";
  for (const auto& c : columns) have += (have.empty() ? "" : ", ") + c;
  throw std::runtime_error("no column " + want + " (columns: " + have + ")");
}

std::vector<double> Table::values(const std::string& name) const {
  const size_t j = column(name);
  std::vector<double> v;
  v.reserve(rows.size());
  for (const auto& r : rows) v.push_back(r[j]);
  return v;
}

void Table::add_column(const std::string& name, const std::vector<double>& v) {
  if (v.size() != rows.size())
    throw std::logic_error("column " + name + ": " + std::to_string(v.size()) + " values for " +
                           std::to_string(rows.size()) + " rows");
  Rows wider;
  wider.reserve(rows.size(), columns.size() + 1);
  std::vector<double> row;
  for (size_t i = 0; i < rows.size(); ++i) {
    row.assign(rows[i].begin(), rows[i].end());
    row.push_back(v[i]);
    wider.push_back(row);
  }
  rows = std::move(wider);
  columns.push_back(name);
}

Table read_csv(const std::string& path) {
  require_regular_file(path);
  errno = 0;
  std::FILE* f = std::fopen(path.c_str(), "rb");
  if (!f) throw io_error(path, "cannot open");
  std::error_code ec;
  const auto file_bytes = std::filesystem::file_size(path, ec);
  Table t;
  std::vector<double> row;  // reused: no allocation per row
  int line_no = 0;
  bool reserved = false;
  auto parse_line = [&](std::string_view line) {
    ++line_no;
    if (line.empty() || line == "\r") return;
    if (t.columns.empty()) {
      // A spreadsheet's "CSV UTF-8" starts with a byte-order mark: not part of the first name.
      if (line_no == 1 && line.substr(0, 3) == "\xEF\xBB\xBF") line.remove_prefix(3);
      t.columns = split_cells(line);
      row.resize(t.columns.size());
      return;
    }
    const size_t n = for_each_cell(line, [&](size_t j, std::string_view c) {
      if (j >= row.size()) return;  // too many: counted, refused below
      if (c.empty() || c == "nan" || c == "NaN") {
        row[j] = std::nan("");
        return;
      }
      double v = 0;
      const auto [p, err] = std::from_chars(c.data(), c.data() + c.size(), v);
      if (err != std::errc() || p != c.data() + c.size())
        throw std::runtime_error(path + ":" + std::to_string(line_no) + ": column '" +
                                 t.columns[j] + "': not a number: '" + std::string(c) + "'");
      row[j] = v;
    });
    if (n != row.size())
      throw std::runtime_error(path + ":" + std::to_string(line_no) + ": " + std::to_string(n) +
                               " cells, header has " + std::to_string(t.columns.size()));
    if (!reserved && !ec && line.size() > 0) {  // from the first row's length: one allocation
      const size_t rows_guess = static_cast<size_t>(file_bytes / (line.size() + 1)) + 16;
      t.rows.reserve(rows_guess + rows_guess / 8, row.size());
      t.lines.reserve(rows_guess + rows_guess / 8);
      reserved = true;
    }
    t.rows.push_back(row);
    t.lines.push_back(line_no);
  };
  // In blocks of 1 MiB: complete lines are parsed, a partial one waits for the next block.
  std::string buf;
  constexpr size_t kBlock = 1 << 20;
  size_t kept = 0;
  try {
    for (;;) {
      buf.resize(kept + kBlock);
      const size_t got = std::fread(buf.data() + kept, 1, kBlock, f);
      const size_t have = kept + got;
      size_t b = 0;
      for (size_t e; (e = std::string_view(buf.data(), have).find('\n', b)) != buf.npos; b = e + 1)
        parse_line(std::string_view(buf.data() + b, e - b));
      kept = have - b;
      std::memmove(buf.data(), buf.data() + b, kept);
      if (got < kBlock) {
        if (std::ferror(f)) throw io_error(path, "read failed");
        if (kept) parse_line(std::string_view(buf.data(), kept));
        break;
      }
    }
  } catch (...) {
    std::fclose(f);
    throw;
  }
  std::fclose(f);
  if (t.columns.empty()) throw std::runtime_error(path + ": empty file, no header row");
  return t;
}

namespace {
// A number as a CSV cell holds it: up to 10 significant digits. Returns one past its end.
char* format_cell(char* buf, size_t size, double v) {
  return std::to_chars(buf, buf + size, v, std::chars_format::general, 10).ptr;
}
}  // namespace

Table as_written(Table table) {
  char buf[64];
  for (auto r : table.rows)
    for (double& v : r)
      if (!std::isnan(v)) std::from_chars(buf, format_cell(buf, sizeof buf, v), v);
  return table;
}

void write_csv(const std::string& path, const Table& table) {
  if (!table.rows.empty() && table.rows.width() != table.columns.size())
    throw std::logic_error(path + ": rows of " + std::to_string(table.rows.width()) +
                           " values for " + std::to_string(table.columns.size()) + " columns");
  errno = 0;
  std::FILE* f = std::fopen(path.c_str(), "wb");
  if (!f) throw io_error(path, "cannot write");
  // Formatted into a buffer (to_chars), written a block at a time.
  std::string out;
  out.reserve(1 << 20);
  bool ok = true;
  auto flush = [&] {
    ok = ok && std::fwrite(out.data(), 1, out.size(), f) == out.size();
    out.clear();
  };
  for (size_t j = 0; j < table.columns.size(); ++j) (out += j ? "," : "") += table.columns[j];
  out += '\n';
  char buf[64];
  for (const auto r : table.rows) {
    for (size_t j = 0; j < r.size(); ++j) {
      if (j) out += ',';
      if (!std::isnan(r[j])) out.append(buf, format_cell(buf, sizeof buf, r[j]));
    }
    out += '\n';
    if (out.size() > (1 << 20) - 1024) flush();
  }
  flush();
  ok = std::fclose(f) == 0 && ok;
  if (!ok) throw io_error(path, "write failed");
}

}  // namespace hilbench::core
