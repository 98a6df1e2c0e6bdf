#pragma once
// Numeric CSV tables: a header row, then rows of numbers. Errors name the file, line and column.
// The numbers are one flat row-major array (no allocation per row); read_csv streams the file in
// blocks, so its peak memory is the table plus one block. A file may be gzip-compressed (X.csv.gz,
// as pandas and MATLAB's gunzip read it): the readers take either, the writers compress a path
// that ends in .gz.
#include <sys/mman.h>

#include <cstddef>
#include <cstdio>
#include <cstdlib>
#include <functional>
#include <initializer_list>
#include <memory>
#include <new>
#include <span>
#include <stdexcept>
#include <string>
#include <string_view>
#include <vector>

namespace hilbench::app {

/// At most max_bytes of s (whole UTF-8 characters), then "... (N bytes)": what an error message
/// quotes of a cell, a name or a line.
std::string excerpt(std::string_view s, size_t max_bytes);

/// Memory for large arrays in transparent huge pages where the kernel offers them (madvise mode):
/// 2 MiB a page fault instead of 4 KiB.
template <typename T>
struct HugePageAllocator {
  using value_type = T;
  HugePageAllocator() = default;
  template <typename U>
  HugePageAllocator(const HugePageAllocator<U>&) {}
  T* allocate(size_t n) {
    constexpr size_t kHuge = size_t{2} << 20;
    const size_t bytes = n * sizeof(T);
    if (bytes < 2 * kHuge) {
      if (void* p = std::malloc(bytes)) return static_cast<T*>(p);
      throw std::bad_alloc();
    }
    void* p = std::aligned_alloc(kHuge, (bytes + kHuge - 1) / kHuge * kHuge);
    if (!p) throw std::bad_alloc();
    ::madvise(p, bytes, MADV_HUGEPAGE);  // advice: without THP it is ignored
    return static_cast<T*>(p);
  }
  void deallocate(T* p, size_t) { std::free(p); }
  template <typename U>
  bool operator==(const HugePageAllocator<U>&) const {
    return true;
  }
};

/// The rows of a Table: row i is a span of `width()` numbers. The width is the first row's.
class Rows {
 public:
  size_t size() const { return width_ ? values_.size() / width_ : 0; }
  bool empty() const { return values_.empty(); }
  size_t width() const { return width_; }
  std::span<double> operator[](size_t i) { return {values_.data() + i * width_, width_}; }
  std::span<const double> operator[](size_t i) const {
    return {values_.data() + i * width_, width_};
  }
  std::span<const double> back() const { return (*this)[size() - 1]; }
  void push_back(std::span<const double> row) {
    if (!width_) width_ = row.size();
    if (row.size() != width_ || !width_)
      throw std::logic_error("table row of " + std::to_string(row.size()) + " values, rows have " +
                             std::to_string(width_));
    values_.insert(values_.end(), row.begin(), row.end());
  }
  void push_back(std::initializer_list<double> row) {
    push_back(std::span<const double>(row.begin(), row.size()));
  }
  void reserve(size_t n_rows, size_t width) { values_.reserve(n_rows * width); }
  /// Another's rows after these (the same width, or these are empty).
  void append(const Rows& more) {
    if (more.empty()) return;
    if (!width_) width_ = more.width_;
    if (more.width_ != width_)
      throw std::logic_error("table rows of " + std::to_string(more.width_) +
                             " values, rows have " + std::to_string(width_));
    values_.insert(values_.end(), more.values_.begin(), more.values_.end());
  }
  const std::vector<double, HugePageAllocator<double>>& values() const { return values_; }

  template <typename Span, typename Base>
  struct Iter {
    Base* rows;
    size_t i;
    Span operator*() const { return (*rows)[i]; }
    Iter& operator++() { return ++i, *this; }
    bool operator!=(const Iter& o) const { return i != o.i; }
  };
  Iter<std::span<double>, Rows> begin() { return {this, 0}; }
  Iter<std::span<double>, Rows> end() { return {this, size()}; }
  Iter<std::span<const double>, const Rows> begin() const { return {this, 0}; }
  Iter<std::span<const double>, const Rows> end() const { return {this, size()}; }

 private:
  size_t width_ = 0;
  std::vector<double, HugePageAllocator<double>> values_;
};

struct Table {
  std::vector<std::string> columns;
  Rows rows;                    // rows[i][j]: row i, column j
  std::vector<int> lines = {};  // the file's line of each row (read_csv; blank lines skip)

  /// Index of a column; throws std::runtime_error naming the column and those that exist.
  size_t column(const std::string& name) const;
  bool has(const std::string& name) const;
  std::vector<double> values(const std::string& name) const;
  /// The file line row i came from (row i + 2 for a table that was not read from a file).
  int line_of(size_t i) const { return i < lines.size() ? lines[i] : static_cast<int>(i) + 2; }
  /// The first of `names` that is a column; throws naming them all and those that exist.
  std::string first_of(const std::vector<std::string>& names) const;
  /// A column appended to every row (`values` has one number per row).
  void add_column(const std::string& name, const std::vector<double>& values);
};

/// A CSV line's cells, split at every comma (empty cells kept), each without surrounding spaces
/// and carriage return.
std::vector<std::string> split_cells(std::string_view line);

/// The file a CSV reader opens for `path`: path itself if it exists, else path + ".gz" if that
/// exists (a compressed run folder), else path (so that the error names what was asked for).
std::string resolve_csv(const std::string& path);
/// Whether resolve_csv finds a file (X.csv or X.csv.gz).
bool csv_exists(const std::string& path);
/// The bytes of text resolve_csv's file holds (gzip: the length its trailer gives), 0 when it
/// cannot be read: what a reader reserves by.
size_t csv_text_bytes(const std::string& path);

/// Reads a numeric CSV (resolve_csv's file; gzip is recognised by its magic bytes). Empty cells and
/// "nan" become NaN; other text is an error with file:line. A plain file of 16 MiB or more is
/// parsed by one thread per core (up to 4), each a part of its lines; `threads` > 0 sets the
/// count (1: one pass) at any size. The same table, lines and errors either way.
Table read_csv(const std::string& path, unsigned threads = 0);
/// Reads a numeric CSV as read_csv does, a row at a time, without holding the rows: `header` gets
/// the column names, then `row` each row's numbers and its file line (a pass over a file larger
/// than memory should hold).
void for_each_row(const std::string& path,
                  const std::function<void(const std::vector<std::string>&)>& header,
                  const std::function<void(std::span<const double>, int line)>& row);
/// Writes a table; numbers with up to 10 significant digits, or a column's `decimals` (digits after
/// the point) where given and >= 0: the precision its quantity has. NaN as an empty cell.
void write_csv(const std::string& path, const Table& table, const std::vector<int>& decimals = {});
/// The table as write_csv writes it and read_csv reads it back (each value rounded as written):
/// what a stage that hands a table on in memory gives its reader.
Table as_written(Table table, const std::vector<int>& decimals = {});

/// A number as a CSV cell holds it, into buf (400 bytes hold any): with `decimals` >= 0 that many
/// digits after the point at most (trailing zeros dropped), else up to 10 significant digits.
/// Returns one past its end.
char* format_cell(char* buf, size_t size, double v, int decimals = -1);

/// Writes a numeric CSV a row at a time, as write_csv does, without holding the rows; gzip -6
/// when the path ends in ".gz" (deflated by a thread of its own while the next block is made).
class CsvWriter {
 public:
  CsvWriter(const std::string& path, const std::vector<std::string>& columns,
            std::vector<int> decimals = {});
  ~CsvWriter();  // without close(): what was written so far stays, errors unreported
  CsvWriter(const CsvWriter&) = delete;
  CsvWriter& operator=(const CsvWriter&) = delete;
  void row(std::span<const double> values);
  void row(std::initializer_list<double> values) { row({values.begin(), values.size()}); }
  /// Writes what is buffered and closes; throws naming the file when any write failed.
  void close();

 private:
  void flush();
  static constexpr size_t kBlock = size_t{1} << 20;
  std::string path_;
  size_t width_;
  std::vector<int> decimals_;
  std::FILE* f_ = nullptr;
  struct Deflater;
  std::unique_ptr<Deflater> gz_;  // when compressing
  std::string out_;
  bool ok_ = true;
};

}  // namespace hilbench::app
