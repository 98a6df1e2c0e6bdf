#include "hilbench/app/csv.hpp"

#include <cerrno>
#include <filesystem>

#include <fcntl.h>
#include <unistd.h>
#include <zlib.h>

#include "hilbench/core/error.hpp"
#include "hilbench/core/io.hpp"

#include <algorithm>
#include <charconv>
#include <cmath>
#include <condition_variable>
#include <cstdio>
#include <cstring>
#include <exception>
#include <mutex>
#include <optional>
#include <stdexcept>
#include <string_view>
#include <thread>

namespace hilbench::app {
using core::io_error;
using core::require_regular_file;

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

namespace {
// The column names for a message: the first dozen, each cut short, and how many more.
std::string names_excerpt(const std::vector<std::string>& columns) {
  std::string have;
  for (size_t i = 0; i < columns.size() && i < 12; ++i)
    have += (have.empty() ? "" : ", ") + excerpt(columns[i], 40);
  if (columns.size() > 12) have += ", ... " + std::to_string(columns.size() - 12) + " more";
  return have;
}
}  // namespace

std::string excerpt(std::string_view s, size_t max_bytes) {
  if (s.size() <= max_bytes) return std::string(s);
  size_t cut = max_bytes;
  while (cut > 0 && (static_cast<unsigned char>(s[cut]) & 0xC0) == 0x80) --cut;  // whole UTF-8
  return std::string(s.substr(0, cut)) + "... (" + std::to_string(s.size()) + " bytes)";
}

size_t Table::column(const std::string& name) const {
  for (size_t i = 0; i < columns.size(); ++i)
    if (columns[i] == name) return i;
  throw Error("no column '" + excerpt(name, 40) + "' (columns: " + names_excerpt(columns) + ")");
}

bool Table::has(const std::string& name) const {
  for (const auto& c : columns)
    if (c == name) return true;
  return false;
}

std::string Table::first_of(const std::vector<std::string>& names) const {
  for (const auto& n : names)
    if (has(n)) return n;
  std::string want;
  for (const auto& n : names) want += (want.empty() ? "'" : " or '") + n + "'";
  throw Error("no column " + want + " (columns: " + names_excerpt(columns) + ")");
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

std::string resolve_csv(const std::string& path) {
  std::error_code ec;
  if (!std::filesystem::exists(path, ec) && std::filesystem::exists(path + ".gz", ec))
    return path + ".gz";
  return path;
}

bool csv_exists(const std::string& path) {
  std::error_code ec;
  return std::filesystem::exists(resolve_csv(path), ec);
}

namespace {

// A file's text: its length (for gzip the trailer's, modulo 2^32, so lifted to at least the
// compressed size: a guess to reserve by, never trusted) and whether it is gzip. {0, false} when
// it cannot be read.
struct Text {
  size_t bytes = 0;
  bool gzip = false;
};
Text text_of(const std::string& path) {
  std::error_code ec;
  const auto bytes = std::filesystem::file_size(path, ec);
  if (ec) return {};
  std::FILE* f = std::fopen(path.c_str(), "rb");
  if (!f) return {};
  unsigned char head[2] = {}, tail[4] = {};
  const bool gz = std::fread(head, 1, 2, f) == 2 && head[0] == 0x1f && head[1] == 0x8b &&
                  bytes >= 20 && std::fseek(f, -4, SEEK_END) == 0 && std::fread(tail, 1, 4, f) == 4;
  std::fclose(f);
  if (!gz) return {static_cast<size_t>(bytes), false};
  uint64_t n = tail[0] | tail[1] << 8 | tail[2] << 16 | uint64_t{tail[3]} << 24;
  while (n < bytes) n += uint64_t{1} << 32;
  return {static_cast<size_t>(n), true};
}

}  // namespace

size_t csv_text_bytes(const std::string& path) {
  return text_of(resolve_csv(path)).bytes;
}

namespace {

// Bounds on what is read: a run's lines are under 1 KiB and its files deflate 3-8x.
constexpr size_t kMaxLineBytes = size_t{1} << 20;
constexpr size_t kMaxColumns = 4096;
constexpr size_t kMaxInflation = 200;

// A line that cannot be read: its number (counted by the parser that met it) and what is wrong.
struct LineError {
  int line;
  std::string what;
};

// The column names in a header line (line_no: its number in the file).
std::vector<std::string> header_cells(std::string_view line, int line_no) {
  // A spreadsheet's "CSV UTF-8" starts with a byte-order mark: not part of the first name.
  if (line_no == 1 && line.substr(0, 3) == "\xEF\xBB\xBF") line.remove_prefix(3);
  return split_cells(line);
}

// The rows of a stream of lines: `header(columns)` once (unless the columns are given: a part of
// a file after its header), then `row(values, line_no, line_bytes)` for each row; line numbers
// count from `line_no`. `read(p, n)` fills p with up to n bytes (fewer only at the end). In blocks
// of 1 MiB: complete lines are parsed, a partial one waits for the next.
template <typename Read, typename Header, typename Row>
int parse_lines(Read&& read, std::vector<std::string> columns, int line_no, Header&& header,
                Row&& on_row) {
  std::vector<double> row(columns.size());  // reused: no allocation per row
  auto parse_line = [&](std::string_view line) {
    ++line_no;
    if (line.empty() || line == "\r") return;
    if (line.size() > kMaxLineBytes)
      throw LineError{line_no, "a line of " + std::to_string(line.size()) +
                                   " bytes: longer than the " +
                                   std::to_string(kMaxLineBytes >> 10) +
                                   " KiB a CSV line may have here (a run's are under 1 KiB)"};
    if (columns.empty()) {
      columns = header_cells(line, line_no);
      if (columns.size() > kMaxColumns)
        throw LineError{line_no, std::to_string(columns.size()) + " columns: more than the " +
                                     std::to_string(kMaxColumns) + " a CSV may have here"};
      row.resize(columns.size());
      header(columns);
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
        throw LineError{line_no, "column '" + excerpt(columns[j], 40) + "': not a number: '" +
                                     excerpt(c, 40) + "'"};
      row[j] = v;
    });
    if (n != row.size())
      throw LineError{line_no,
                      std::to_string(n) + " cells, header has " + std::to_string(columns.size())};
    on_row(std::span<const double>(row), line_no, line.size());
  };
  std::string buf;
  constexpr size_t kBlock = 1 << 20;
  for (size_t kept = 0;;) {
    buf.resize(kept + kBlock);
    const size_t got = read(buf.data() + kept, kBlock);
    const size_t have = kept + got;
    size_t b = 0;
    for (size_t e; (e = std::string_view(buf.data(), have).find('\n', b)) != buf.npos; b = e + 1)
      parse_line(std::string_view(buf.data() + b, e - b));
    kept = have - b;
    if (kept > kMaxLineBytes)  // no line end in sight: refused before it is held whole
      throw LineError{line_no + 1, "a line longer than the " + std::to_string(kMaxLineBytes >> 10) +
                                       " KiB a CSV line may have here (a run's are under 1 KiB)"};
    std::memmove(buf.data(), buf.data() + b, kept);
    if (got < kBlock) {
      if (kept) parse_line(std::string_view(buf.data(), kept));
      return line_no;
    }
  }
}

std::runtime_error line_error(const std::string& path, const LineError& e) {
  return std::runtime_error(path + ":" + std::to_string(e.line) + ": " + e.what);
}

// The parser both readers share, on a whole file (plain or gzip).
template <typename Header, typename Row>
void parse_csv(const std::string& path, Header&& header, Row&& on_row) {
  require_regular_file(path);
  errno = 0;
  // zlib reads a file that is not gzip as it is (its "transparent" mode, straight into the block).
  gzFile f = gzopen(path.c_str(), "rb");
  if (!f) throw io_error(path, "cannot open");
  gzbuffer(f, 1 << 17);
  bool have_header = false;
  const bool gzip = !gzdirect(f);
  std::error_code ec;
  const auto packed = static_cast<size_t>(std::filesystem::file_size(path, ec));
  size_t text_bytes = 0;
  auto read = [&](char* p, size_t n) {
    const int n_read = gzread(f, p, static_cast<unsigned>(n));
    const size_t got = n_read > 0 ? static_cast<size_t>(n_read) : 0;
    text_bytes += got;
    // A run's CSVs deflate 3-20x; a bomb, thousands of times.
    if (gzip && text_bytes > (size_t{16} << 20) && text_bytes / kMaxInflation > packed)
      throw Error(path + ": its text grows past " + std::to_string(kMaxInflation) +
                  " times its compressed size (" + std::to_string(packed) +
                  " bytes): not a CSV hilbench wrote; refused");
    if (got < n) {
      int code = Z_OK;
      const char* why = gzerror(f, &code);
      // A compressed file cut short (its writer killed) ends without its trailer.
      if (code == Z_BUF_ERROR)
        throw Error(path + ": gzip stream cut short (the file was not finished)");
      if (code == Z_ERRNO) throw io_error(path, "read failed");
      if (code != Z_OK) throw Error(path + ": not readable gzip (" + why + ")");
    }
    return got;
  };
  try {
    parse_lines(
        read, {}, 0,
        [&](const std::vector<std::string>& c) {
          have_header = true;
          header(c);
        },
        on_row);
  } catch (const LineError& e) {
    gzclose(f);
    throw line_error(path, e);
  } catch (...) {
    gzclose(f);
    throw;
  }
  gzclose(f);
  if (!have_header) throw Error(path + ": empty file, no header row");
}

// A plain file of this size or more is read by several threads, each a part of its lines.
constexpr size_t kParallelBytes = size_t{16} << 20;

// read_csv on a plain file in `parts` threads: the header first, then the lines after it cut into
// parts at line ends, each parsed into its own rows; the rows and their lines joined in order. The
// same table, lines and errors as one pass gives.
Table read_csv_parts(const std::string& path, size_t file_bytes, size_t parts) {
  require_regular_file(path);
  errno = 0;
  const int fd = ::open(path.c_str(), O_RDONLY | O_CLOEXEC);
  if (fd < 0) throw io_error(path, "cannot open");
  struct Close {
    int fd;
    ~Close() { ::close(fd); }
  } close_fd{fd};
  auto pread_all = [&](char* p, size_t n, size_t at) {
    size_t got = 0;
    while (got < n) {
      const ssize_t k = ::pread(fd, p + got, n - got, static_cast<off_t>(at + got));
      if (k < 0 && errno == EINTR) continue;
      if (k < 0) throw io_error(path, "read failed");
      if (k == 0) break;
      got += static_cast<size_t>(k);
    }
    return got;
  };
  // The header: the first line that is not blank (as the one-pass parser finds it).
  Table t;
  size_t body = 0;  // where the lines after the header start
  int header_line = 0;
  {
    std::string head(std::min<size_t>(file_bytes, 1 << 16), '\0');
    head.resize(pread_all(head.data(), head.size(), 0));
    for (size_t b = 0;;) {
      const size_t e = head.find('\n', b);
      if (e == std::string::npos) return {};  // a header longer than 64 KiB: not this path
      const std::string_view line(head.data() + b, e - b);
      ++header_line;
      b = e + 1;
      if (line.empty() || line == "\r") continue;
      t.columns = header_cells(line, header_line);
      body = b;
      break;
    }
  }
  // Part k covers [cut[k], cut[k+1]), each cut just after a line end.
  std::vector<size_t> cut = {body};
  for (size_t k = 1; k < parts; ++k) {
    size_t at = std::max(cut.back(), body + (file_bytes - body) * k / parts);
    char c[4096];
    for (size_t got; (got = pread_all(c, sizeof c, at)) > 0; at += got)
      if (const void* nl = std::memchr(c, '\n', got)) {
        at += static_cast<size_t>(static_cast<const char*>(nl) - c) + 1;
        break;
      }
    cut.push_back(std::min(at, file_bytes));
  }
  cut.push_back(file_bytes);
  struct Part {
    Rows rows;
    std::vector<int> lines;
    int n_lines = 0;
    std::optional<LineError> error;
    std::exception_ptr failure;
  };
  std::vector<Part> part(parts);
  auto parse_part = [&](size_t k) {
    Part& pt = part[k];
    Rows& rows = k ? pt.rows : t.rows;  // the first part's rows are the table's: no copy
    std::vector<int>& lines = k ? pt.lines : t.lines;
    size_t at = cut[k];
    const size_t end = cut[k + 1];
    bool reserved = false;
    try {
      pt.n_lines = parse_lines(
          [&](char* p, size_t n) {
            const size_t got = pread_all(p, std::min(n, end - at), at);
            at += got;
            return got;
          },
          t.columns, 0, [](const std::vector<std::string>&) {},
          [&](std::span<const double> row, int line_no, size_t line_bytes) {
            if (!reserved && line_bytes > 0) {
              const size_t guess = (k ? end - cut[k] : file_bytes) / (line_bytes + 1) + 16;
              rows.reserve(guess + guess / 8, row.size());
              lines.reserve(guess + guess / 8);
              reserved = true;
            }
            rows.push_back(row);
            lines.push_back(line_no);
          });
    } catch (const LineError& e) {
      pt.error = e;
    } catch (...) {
      pt.failure = std::current_exception();
    }
  };
  std::vector<std::thread> threads;
  for (size_t k = 1; k < parts; ++k) threads.emplace_back(parse_part, k);
  parse_part(0);
  for (auto& th : threads) th.join();
  // In file order: the first part's failure is the one a single pass would have met.
  int base = header_line;
  for (size_t k = 0; k < parts; ++k) {
    Part& pt = part[k];
    if (pt.error) throw line_error(path, {base + pt.error->line, pt.error->what});
    if (pt.failure) std::rethrow_exception(pt.failure);
    if (k) {
      t.rows.append(pt.rows);
      for (const int l : pt.lines) t.lines.push_back(base + l);
      pt.rows = Rows();  // freed before the next part is copied
    } else {
      for (int& l : t.lines) l += base;
    }
    base += pt.n_lines;
  }
  return t;
}

}  // namespace

Table read_csv(const std::string& path_asked, unsigned threads) {
  const std::string path = resolve_csv(path_asked);
  const Text text = text_of(path);
  const size_t file_bytes = text.bytes;
  const size_t parts =
      threads ? threads : std::clamp<size_t>(std::thread::hardware_concurrency(), 1, 4);
  if (file_bytes && !text.gzip && parts > 1 && (threads > 1 || file_bytes >= kParallelBytes)) {
    Table t = read_csv_parts(path, file_bytes, parts);
    if (!t.columns.empty()) return t;
  }
  Table t;
  bool reserved = false;
  parse_csv(
      path, [&](const std::vector<std::string>& columns) { t.columns = columns; },
      [&](std::span<const double> row, int line_no, size_t line_bytes) {
        if (!reserved && file_bytes && line_bytes > 0) {  // the first row's length: one allocation
          const size_t rows_guess = static_cast<size_t>(file_bytes / (line_bytes + 1)) + 16;
          t.rows.reserve(rows_guess + rows_guess / 8, row.size());
          t.lines.reserve(rows_guess + rows_guess / 8);
          reserved = true;
        }
        t.rows.push_back(row);
        t.lines.push_back(line_no);
      });
  return t;
}

void for_each_row(const std::string& path,
                  const std::function<void(const std::vector<std::string>&)>& header,
                  const std::function<void(std::span<const double>, int)>& row) {
  parse_csv(resolve_csv(path), header,
            [&](std::span<const double> values, int line_no, size_t) { row(values, line_no); });
}

char* format_cell(char* buf, size_t size, double v, int decimals) {
  if (decimals >= 0) {
    char* end = std::to_chars(buf, buf + size, v, std::chars_format::fixed, decimals).ptr;
    if (decimals > 0) {  // trailing zeros say nothing: 0.400000 is 0.4, 2.000000 is 2
      while (end[-1] == '0') --end;
      if (end[-1] == '.') --end;
    }
    if (end - buf == 2 && buf[0] == '-' && buf[1] == '0') buf[0] = '0', --end;  // -0 is 0
    return end;
  }
  return std::to_chars(buf, buf + size, v, std::chars_format::general, 10).ptr;
}

Table as_written(Table table, const std::vector<int>& decimals) {
  char buf[400];
  for (auto r : table.rows)
    for (size_t j = 0; j < r.size(); ++j)
      if (!std::isnan(r[j]))
        std::from_chars(
            buf, format_cell(buf, sizeof buf, r[j], j < decimals.size() ? decimals[j] : -1), r[j]);
  return table;
}

// gzip's deflate is slower than making the text (30 MB/s here): a thread compresses one block
// while the writer fills the next.
struct CsvWriter::Deflater {
  gzFile f;
  std::mutex m;
  std::condition_variable cv;
  std::string block;  // handed over: being compressed while `busy`
  bool busy = false, done = false, ok = true;
  std::thread th;  // last: starts once the rest is made

  explicit Deflater(gzFile file) : f(file), th([this] { run(); }) {}
  void run() {
    std::unique_lock lk(m);
    for (;;) {
      cv.wait(lk, [&] { return busy || done; });
      if (!busy) return;
      lk.unlock();
      const bool wrote = gzwrite(f, block.data(), static_cast<unsigned>(block.size())) ==
                         static_cast<int>(block.size());
      lk.lock();
      ok = ok && wrote;
      busy = false;
      cv.notify_all();
    }
  }
  // Takes `out`'s bytes (out gets the last block's buffer back, empty) once the last is done.
  void put(std::string& out) {
    if (out.empty()) return;
    std::unique_lock lk(m);
    cv.wait(lk, [&] { return !busy; });
    block.swap(out);
    out.clear();
    busy = true;
    cv.notify_all();
  }
  // Waits for the last block, stops the thread and closes the file: whether every write worked.
  bool finish() {
    {
      std::unique_lock lk(m);
      cv.wait(lk, [&] { return !busy; });
      done = true;
      cv.notify_all();
    }
    th.join();
    return gzclose(f) == Z_OK && ok;
  }
};

CsvWriter::CsvWriter(const std::string& path, const std::vector<std::string>& columns,
                     std::vector<int> decimals)
    : path_(path), width_(columns.size()), decimals_(std::move(decimals)) {
  errno = 0;
  if (path.ends_with(".gz")) {
    gzFile f = gzopen(path.c_str(), "wb6");
    if (!f) throw io_error(path, "cannot write");
    gzbuffer(f, 1 << 17);
    gz_ = std::make_unique<Deflater>(f);
    gz_->block.reserve(kBlock + 4096);
  } else {
    f_ = std::fopen(path.c_str(), "wb");
    if (!f_) throw io_error(path, "cannot write");
  }
  out_.reserve(kBlock + 4096);
  for (size_t j = 0; j < columns.size(); ++j) (out_ += j ? "," : "") += columns[j];
  out_ += '\n';
}

CsvWriter::~CsvWriter() {
  if (f_ || gz_) {  // not closed: an error unwinds; what was written so far stays
    flush();
    if (f_) std::fclose(f_);
    if (gz_) gz_->finish();
  }
}

void CsvWriter::row(std::span<const double> values) {
  if (values.size() != width_)
    throw std::logic_error(path_ + ": a row of " + std::to_string(values.size()) + " values for " +
                           std::to_string(width_) + " columns");
  char buf[400];  // a fixed-point double's longest form
  for (size_t j = 0; j < values.size(); ++j) {
    if (j) out_ += ',';
    if (!std::isnan(values[j]))
      out_.append(
          buf, format_cell(buf, sizeof buf, values[j], j < decimals_.size() ? decimals_[j] : -1));
  }
  out_ += '\n';
  if (out_.size() > kBlock) flush();
}

void CsvWriter::flush() {
  if (gz_)
    gz_->put(out_);
  else
    ok_ = ok_ && std::fwrite(out_.data(), 1, out_.size(), f_) == out_.size();
  out_.clear();
}

void CsvWriter::close() {
  if (!f_ && !gz_) return;
  flush();
  if (gz_) ok_ = gz_->finish() && ok_;
  if (f_) ok_ = std::fclose(f_) == 0 && ok_;
  f_ = nullptr, gz_.reset();
  if (!ok_) throw io_error(path_, "write failed");
}

void write_csv(const std::string& path, const Table& table, const std::vector<int>& decimals) {
  if (!table.rows.empty() && table.rows.width() != table.columns.size())
    throw std::logic_error(path + ": rows of " + std::to_string(table.rows.width()) +
                           " values for " + std::to_string(table.columns.size()) + " columns");
  CsvWriter w(path, table.columns, decimals);
  for (const auto r : table.rows) w.row(r);
  w.close();
}

}  // namespace hilbench::app
