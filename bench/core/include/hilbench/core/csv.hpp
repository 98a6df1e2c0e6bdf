#pragma once
// Numeric CSV tables: a header row, then rows of numbers. Errors name the file, line and column.
#include <map>
#include <string>
#include <vector>

namespace hilbench::core {

struct Table {
  std::vector<std::string> columns;
  std::vector<std::vector<double>> rows;  // rows[i][j]: row i, column j
  std::vector<int> lines = {};  // the file's line of each row (read_csv; blank lines skip)

  /// Index of a column; throws std::runtime_error naming the column and those that exist.
  size_t column(const std::string& name) const;
  bool has(const std::string& name) const;
  std::vector<double> values(const std::string& name) const;
  /// The file line row i came from (row i + 2 for a table that was not read from a file).
  int line_of(size_t i) const { return i < lines.size() ? lines[i] : static_cast<int>(i) + 2; }
  /// The first of `names` that is a column; throws naming them all and those that exist.
  std::string first_of(const std::vector<std::string>& names) const;
};

/// Reads a numeric CSV. Empty cells and "nan" become NaN; other text is an error with file:line.
Table read_csv(const std::string& path);
/// Writes a table; numbers with up to 10 significant digits, NaN as an empty cell.
void write_csv(const std::string& path, const Table& table);
/// The table as write_csv writes it and read_csv reads it back (each value rounded to 10
/// significant digits): what a stage that hands a table on in memory gives its reader.
Table as_written(Table table);

}  // namespace hilbench::core
