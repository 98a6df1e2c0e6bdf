#include "hilbench/core/csv.hpp"

#include <cerrno>
#include <filesystem>

#include "hilbench/core/io.hpp"

#include <charconv>
#include <cmath>
#include <fstream>
#include <sstream>
#include <stdexcept>

namespace hilbench::core {

namespace {
std::vector<std::string> split(const std::string& line) {
  std::vector<std::string> out;
  std::string cell;
  std::istringstream in(line);
  while (std::getline(in, cell, ',')) {
    while (!cell.empty() && (cell.back() == '\r' || cell.back() == ' ')) cell.pop_back();
    size_t b = cell.find_first_not_of(' ');
    out.push_back(b == std::string::npos ? std::string() : cell.substr(b));
  }
  if (!line.empty() && line.back() == ',') out.emplace_back();
  return out;
}
}  // namespace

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

Table read_csv(const std::string& path) {
  require_regular_file(path);
  errno = 0;
  std::ifstream in(path);
  if (!in) throw io_error(path, "cannot open");
  Table t;
  std::string line;
  int line_no = 0;
  while (std::getline(in, line)) {
    ++line_no;
    if (line.empty() || line == "\r") continue;
    if (t.columns.empty()) {
      // A spreadsheet's "CSV UTF-8" starts with a byte-order mark: not part of the first name.
      if (line_no == 1 && line.rfind("\xEF\xBB\xBF", 0) == 0) line.erase(0, 3);
      t.columns = split(line);
      continue;
    }
    auto cells = split(line);
    if (cells.size() != t.columns.size())
      throw std::runtime_error(path + ":" + std::to_string(line_no) + ": " +
                               std::to_string(cells.size()) + " cells, header has " +
                               std::to_string(t.columns.size()));
    std::vector<double> row(cells.size());
    for (size_t j = 0; j < cells.size(); ++j) {
      const std::string& c = cells[j];
      if (c.empty() || c == "nan" || c == "NaN") {
        row[j] = std::nan("");
        continue;
      }
      double v = 0;
      auto [p, ec] = std::from_chars(c.data(), c.data() + c.size(), v);
      if (ec != std::errc() || p != c.data() + c.size())
        throw std::runtime_error(path + ":" + std::to_string(line_no) + ": column '" +
                                 t.columns[j] + "': not a number: '" + c + "'");
      row[j] = v;
    }
    t.rows.push_back(std::move(row));
    t.lines.push_back(line_no);
  }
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
  for (auto& r : table.rows)
    for (double& v : r)
      if (!std::isnan(v)) std::from_chars(buf, format_cell(buf, sizeof buf, v), v);
  return table;
}

void write_csv(const std::string& path, const Table& table) {
  errno = 0;
  std::ofstream out(path);
  if (!out) throw io_error(path, "cannot write");
  for (size_t j = 0; j < table.columns.size(); ++j) out << (j ? "," : "") << table.columns[j];
  out << '\n';
  char buf[64];
  for (const auto& r : table.rows) {
    for (size_t j = 0; j < r.size(); ++j) {
      if (j) out << ',';
      if (std::isnan(r[j])) continue;
      out.write(buf, format_cell(buf, sizeof buf, r[j]) - buf);
    }
    out << '\n';
  }
  out.close();
  if (!out) throw io_error(path, "write failed");
}

}  // namespace hilbench::core
