// The run-file CSV (bench/app): precision, blocks, gzip, parts, and what a bad file is told.
#include <gtest/gtest.h>

#include <unistd.h>
#include <cmath>
#include <cstdio>
#include <filesystem>
#include <fstream>
#include <string>
#include <thread>

#include "hilbench/app/csv.hpp"

using namespace hilbench;

// A column's precision (digits after the point) is what the file holds and what as_written gives;
// trailing zeros and the sign of a zero are left out; the HMR2300R's counts survive 6 decimals.
TEST(Csv, ColumnsWrittenAtTheirPrecisionReadBackAsAsWrittenSays) {
  char b[400];
  auto cell = [&](double v, int d) { return std::string(b, app::format_cell(b, sizeof b, v, d)); };
  EXPECT_EQ(cell(0.4, 6), "0.4");
  EXPECT_EQ(cell(2.0, 6), "2");
  EXPECT_EQ(cell(-0.0000001, 6), "0");
  EXPECT_EQ(cell(6064.0 / 15000, 6), "0.404267");
  EXPECT_EQ(cell(-59.123456789, 5), "-59.12346");
  EXPECT_EQ(cell(1.0, 0), "1");
  EXPECT_EQ(cell(0.05649350649350649, -1), "0.05649350649");  // 10 significant digits
  app::Table t{{"t_s", "x_gauss", "flag"}, {}};
  for (int i = 0; i < 5000; ++i)
    t.rows.push_back({28800 + i / 154.0, (i % 30000 - 15000) / 15000.0, double(i % 2)});
  const std::vector<int> decimals = {6, 6, 0};
  const std::string path = ::testing::TempDir() + "/csv_decimals_" + std::to_string(::getpid());
  {
    app::CsvWriter w(path + ".csv", t.columns, decimals);
    for (const auto r : t.rows) w.row(r);
    w.close();
  }
  const app::Table back = app::read_csv(path + ".csv");
  const app::Table want = app::as_written(t, decimals);
  ASSERT_EQ(back.rows.size(), t.rows.size());
  for (size_t i = 0; i < t.rows.size(); ++i) {
    for (size_t j = 0; j < 3; ++j) ASSERT_EQ(back.rows[i][j], want.rows[i][j]) << i << "," << j;
    EXPECT_EQ(std::lround(back.rows[i][1] * 15000), std::lround(t.rows[i][1] * 15000)) << i;
    EXPECT_NEAR(back.rows[i][0], t.rows[i][0], 0.5e-6) << i;
  }
  EXPECT_THROW(app::CsvWriter(path + "_w.csv", t.columns).row({1.0, 2.0}), std::logic_error);
  EXPECT_THROW(app::CsvWriter("/nonexistent-dir/x.csv", t.columns), std::runtime_error);
}

// The CSV reader works a block (1 MiB) at a time: rows cut by a block's end, CRLF line ends, a
// last line without a newline, NaN cells and blank lines all read back as written.
TEST(Csv, ReadsBackWhatItWritesAcrossBlocksCrlfAndALastLineWithoutNewline) {
  app::Table t{{"t_s", "x_gauss", "note"}, {}};
  for (int i = 0; i < 200000; ++i)  // ~5 MiB: four block boundaries, each inside some row
    t.rows.push_back({i * 0.01, std::sin(i * 1e-3) * 0.55, i % 97 ? 1.0 / (i + 1) : std::nan("")});
  const std::string path = ::testing::TempDir() + "/csv_blocks_" + std::to_string(::getpid());
  app::write_csv(path + ".csv", t);
  const app::Table back = app::read_csv(path + ".csv");
  ASSERT_EQ(back.columns, t.columns);
  ASSERT_EQ(back.rows.size(), t.rows.size());
  const app::Table want = app::as_written(t);
  for (size_t i = 0; i < t.rows.size(); ++i)
    for (size_t j = 0; j < 3; ++j) {
      if (std::isnan(want.rows[i][j]))
        EXPECT_TRUE(std::isnan(back.rows[i][j])) << i;
      else
        ASSERT_EQ(back.rows[i][j], want.rows[i][j]) << "row " << i << " column " << j;
    }
  EXPECT_EQ(back.line_of(199999), 200001);
  // A row at a time (the long run's passes over mag.csv): the same numbers and lines.
  size_t k = 0;
  std::vector<std::string> columns;
  app::for_each_row(
      path + ".csv", [&](const std::vector<std::string>& c) { columns = c; },
      [&](std::span<const double> row, int line) {
        ASSERT_LT(k, back.rows.size());
        EXPECT_EQ(line, back.line_of(k));
        for (size_t j = 0; j < 2; ++j) ASSERT_EQ(row[j], back.rows[k][j]) << "row " << k;
        EXPECT_EQ(std::isnan(row[2]), std::isnan(back.rows[k][2])) << k;
        ++k;
      });
  EXPECT_EQ(columns, t.columns);
  EXPECT_EQ(k, back.rows.size());
  {
    std::ofstream o(path + "_crlf.csv", std::ios::binary);
    o << "t_s , x\r\n\r\n0.5, 1\r\n\n1.5,nan\r\n2.5 ,3";  // no newline at the end
  }
  const app::Table crlf = app::read_csv(path + "_crlf.csv");
  ASSERT_EQ(crlf.columns, (std::vector<std::string>{"t_s", "x"}));
  ASSERT_EQ(crlf.rows.size(), 3u);
  EXPECT_EQ(crlf.rows[2][1], 3.0);
  EXPECT_TRUE(std::isnan(crlf.rows[1][1]));
  EXPECT_EQ(crlf.line_of(2), 6);
  {
    std::ofstream o(path + "_bad.csv");
    o << "t_s,x\n0,1\n1,2,3\n";
  }
  try {
    app::read_csv(path + "_bad.csv");
    ADD_FAILURE() << "a row with an extra cell was read";
  } catch (const std::runtime_error& e) {
    EXPECT_NE(std::string(e.what()).find("_bad.csv:3: 3 cells, header has 2"), std::string::npos)
        << e.what();
  }
}

// A large plain CSV is parsed in parts by several threads (read_csv's default from 16 MiB): the
// same numbers, NaNs and file lines as one pass, whatever the part count, with blank lines, CRLF
// and a byte-order mark; a bad cell deep in a later part names its line in the whole file.
TEST(Csv, APlainFileReadInPartsIsTheOnePassTable) {
  const std::string path =
      ::testing::TempDir() + "/csv_parts_" + std::to_string(::getpid()) + ".csv";
  {
    std::ofstream o(path, std::ios::binary);
    o << "\xEF\xBB\xBFt_s,x_gauss,y_gauss\r\n\n";
    char b[128];
    for (int i = 0; i < 600000; ++i) {
      if (i % 9973 == 0) o << (i % 2 ? "\n" : "\r\n");  // blank lines here and there
      const int n = std::snprintf(b, sizeof b, "%.6f,%.10g,%s%s", i / 154.0, std::sin(i * 1e-3),
                                  i % 1000 == 7 ? "nan" : std::to_string(i % 97).c_str(),
                                  i % 3 ? "\n" : "\r\n");
      o.write(b, n);
    }
    o << "1e9,2,3";  // no newline at the end
  }
  ASSERT_GT(std::filesystem::file_size(path), size_t{16} << 20);  // the default reads it in parts
  const app::Table one = app::read_csv(path, 1);
  ASSERT_EQ(one.columns, (std::vector<std::string>{"t_s", "x_gauss", "y_gauss"}));
  ASSERT_EQ(one.rows.size(), 600001u);
  EXPECT_EQ(one.line_of(0), 4);  // the header, a blank line, the first row's blank line
  for (unsigned parts : {0u, 2u, 3u, 4u, 7u}) {
    const app::Table t = app::read_csv(path, parts);
    ASSERT_EQ(t.columns, one.columns) << parts;
    ASSERT_EQ(t.rows.size(), one.rows.size()) << parts;
    ASSERT_EQ(t.lines, one.lines) << parts;
    for (size_t i = 0; i < t.rows.size(); ++i)
      for (size_t j = 0; j < 3; ++j)
        if (std::isnan(one.rows[i][j]))
          ASSERT_TRUE(std::isnan(t.rows[i][j])) << parts << " row " << i;
        else
          ASSERT_EQ(t.rows[i][j], one.rows[i][j]) << parts << " row " << i << " col " << j;
  }
  // A bad cell at three quarters of the file: the one pass and every part count name it alike.
  {
    std::fstream f(path, std::ios::in | std::ios::out | std::ios::binary);
    f.seekp(static_cast<std::streamoff>(std::filesystem::file_size(path) * 3 / 4));
    f.write("x", 1);
  }
  std::string want;
  try {
    app::read_csv(path, 1);
  } catch (const std::runtime_error& e) {
    want = e.what();
  }
  ASSERT_NE(want.find(path + ":"), std::string::npos) << want;
  for (unsigned parts : {2u, 4u}) {
    try {
      app::read_csv(path, parts);
      ADD_FAILURE() << parts << " parts read a bad cell";
    } catch (const std::runtime_error& e) {
      EXPECT_EQ(std::string(e.what()), want) << parts;
    }
  }
  std::filesystem::remove(path);
}

// A compressed run folder (hilbench run --compress): X.csv.gz is gzip that gunzip, pandas and
// MATLAB read; asked for X.csv, the readers find X.csv.gz and read the same numbers, a row at a
// time too; a file cut short (its writer killed) is an error naming it, never a short table.
TEST(Csv, GzipFilesReadBackAsTheirPlainTwinAndAFileCutShortIsAnError) {
  app::Table t{{"t_s", "x_gauss"}, {}};
  for (int i = 0; i < 300000; ++i) t.rows.push_back({i / 154.0, std::sin(i * 1e-3) * 0.55});
  const std::string dir = ::testing::TempDir() + "/csv_gz_" + std::to_string(::getpid());
  std::filesystem::create_directories(dir);
  app::write_csv(dir + "/plain.csv", t, {6, 6});
  app::write_csv(dir + "/packed.csv.gz", t, {6, 6});
  const auto plain_bytes = std::filesystem::file_size(dir + "/plain.csv");
  const auto gz_bytes = std::filesystem::file_size(dir + "/packed.csv.gz");
  EXPECT_LT(gz_bytes * 2, plain_bytes);  // it is compressed
  // Real gzip: the system's gunzip gives the plain file byte for byte.
  ASSERT_EQ(
      std::system(("gunzip -c " + dir + "/packed.csv.gz | cmp -s - " + dir + "/plain.csv").c_str()),
      0);
  EXPECT_EQ(app::resolve_csv(dir + "/packed.csv"), dir + "/packed.csv.gz");
  EXPECT_EQ(app::resolve_csv(dir + "/plain.csv"), dir + "/plain.csv");
  EXPECT_TRUE(app::csv_exists(dir + "/packed.csv"));
  EXPECT_FALSE(app::csv_exists(dir + "/none.csv"));
  const app::Table a = app::read_csv(dir + "/plain.csv"), b = app::read_csv(dir + "/packed.csv");
  ASSERT_EQ(b.columns, a.columns);
  ASSERT_EQ(b.rows.size(), a.rows.size());
  EXPECT_TRUE(std::equal(a.rows.values().begin(), a.rows.values().end(), b.rows.values().begin()));
  EXPECT_EQ(b.line_of(299999), 300001);
  size_t k = 0;
  app::for_each_row(
      dir + "/packed.csv", [](const std::vector<std::string>&) {},
      [&](std::span<const double> row, int) { ASSERT_EQ(row[1], a.rows[k++][1]); });
  EXPECT_EQ(k, a.rows.size());
  // Cut short: the first half of the compressed bytes, as a killed writer leaves them.
  {
    std::ifstream in(dir + "/packed.csv.gz", std::ios::binary);
    std::string bytes((std::istreambuf_iterator<char>(in)), {});
    std::ofstream(dir + "/cut.csv.gz", std::ios::binary) << bytes.substr(0, bytes.size() / 2);
    std::ofstream(dir + "/junk.csv.gz", std::ios::binary)
        << bytes.substr(0, 10) << std::string(5000, '\x55');
  }
  for (const char* name : {"cut", "junk"}) {
    try {
      app::read_csv(dir + "/" + name + ".csv");
      ADD_FAILURE() << name << ": read without an error";
    } catch (const std::runtime_error& e) {
      EXPECT_NE(std::string(e.what()).find(std::string(name) + ".csv.gz"), std::string::npos)
          << e.what();
      EXPECT_NE(std::string(e.what()).find("gzip"), std::string::npos) << e.what();
    }
  }
  std::filesystem::remove_all(dir);
}

// Bounded inputs (issue 31): a compressed file whose text grows far past what a run writes, a line
// past 1 MiB or a header of thousands of columns is refused naming the file, soon (never read
// whole), and every message quotes at most a short excerpt.
TEST(Csv, ABombALongLineAndAWideHeaderAreRefusedWithShortMessages) {
  const std::string dir = ::testing::TempDir() + "/csv_bounds_" + std::to_string(::getpid());
  std::filesystem::create_directories(dir);
  auto refused = [](const std::string& path) -> std::string {
    try {
      app::read_csv(path);
    } catch (const std::exception& e) {
      return e.what();
    }
    return "(read)";
  };
  // 64 MiB of one line, gzip -9: ~64 KB on disk.
  ASSERT_EQ(
      std::system(("{ printf 't_s,x\\n'; head -c 67108864 /dev/zero | tr '\\0' 7; } | gzip -9 > " +
                   dir + "/line.csv.gz")
                      .c_str()),
      0);
  std::string e = refused(dir + "/line.csv.gz");
  EXPECT_NE(e.find("line.csv.gz:2: a line longer than the 1024 KiB"), std::string::npos) << e;
  // 128 MiB of short rows that deflate ~1000x (a run's files: 3-20x).
  ASSERT_EQ(
      std::system(("{ printf 'a,b,c,d,e,f,g,h\\n'; yes 1,1,1,1,1,1,1,1 | head -c 134217728; } "
                   "| gzip -9 > " +
                   dir + "/bomb.csv.gz")
                      .c_str()),
      0);
  e = refused(dir + "/bomb.csv.gz");
  EXPECT_NE(e.find("bomb.csv.gz: its text grows past 200 times its compressed size"),
            std::string::npos)
      << e;
  // A header of 5000 columns; a cell of 10 kB that is not a number.
  {
    std::ofstream f(dir + "/wide.csv");
    for (int i = 0; i < 5000; ++i) f << (i ? "," : "") << "column_" << i;
    f << "\n";
  }
  e = refused(dir + "/wide.csv");
  EXPECT_NE(e.find("wide.csv:1: 5000 columns: more than the 4096"), std::string::npos) << e;
  {
    std::ofstream f(dir + "/cell.csv");
    f << "t_s,x\n0," << std::string(10000, 'z') << "\n";
  }
  e = refused(dir + "/cell.csv");
  EXPECT_NE(e.find("cell.csv:2: column 'x': not a number: 'zzzz"), std::string::npos) << e;
  EXPECT_LT(e.size(), 200u) << e;
  app::Table t{{"t_s"}, {}};
  for (int i = 0; i < 3000; ++i) t.columns.push_back(std::string("c").append(std::to_string(i)));
  try {
    t.column("nope");
    ADD_FAILURE();
  } catch (const std::exception& x) {
    EXPECT_LT(std::string(x.what()).size(), 400u) << x.what();
    EXPECT_NE(std::string(x.what()).find("2989 more"), std::string::npos) << x.what();
  }
  std::filesystem::remove_all(dir);
}
