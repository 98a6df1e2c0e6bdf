#include <gtest/gtest.h>

#include <unistd.h>
#include <algorithm>
#include <cmath>
#include <cstdio>
#include <filesystem>
#include <fstream>
#include <map>
#include <nlohmann/json.hpp>
#include <sstream>
#include <stdexcept>
#include <string>
#include <thread>
#include <vector>

#include "hilbench/sensors/bn250.hpp"
#include "hilbench/sensors/hmr2300r.hpp"

using namespace hilbench;
using namespace hilbench::sensors;

TEST(Hmr2300rFrame, DatasheetValuesAreTwosComplementHighByteFirst) {
  // Datasheet: 0x7530 = +2 G, 0xE2B4 = -0.5 G, 0x8AD0 = -2 G.
  const auto f = hmr2300r::encode_binary(hmr2300r::counts_from_gauss({2.0, -0.5, -2.0}));
  const std::string want = {'\x75', '\x30', '\xE2', '\xB4', '\x8A', '\xD0', '\x0D'};
  EXPECT_EQ(f, want);
  EXPECT_EQ(hmr2300r::encode_ascii({-2456, 1234, -234}), "-02,456  +01,234  -00,234  \r");
}

TEST(Hmr2300rDecoder, KeepsSyncWhenDataBytesAreCarriageReturnsAndResyncsAfterGarbage) {
  // 0x0D0D in every axis: a decoder that trusts CR alone loses these frames.
  std::string s;
  for (int i = 0; i < 10; ++i)
    s += hmr2300r::encode_binary({0x0D0D, static_cast<int16_t>(i), -0x0D0D});
  s += "BINARY ON\r";  // a command reply mixed into the stream
  // A torn frame. (Garbage that happens to form an in-range 7-byte frame in rhythm is, by the wire
  // format, a frame: "\x12\x34" here would make "_ON\r\x12\x34\r" one. 0x7FFF is beyond +/-2 G.)
  s += std::string("\x7F\xFF\x0D", 3);
  for (int i = 0; i < 10; ++i) s += hmr2300r::encode_binary({100, static_cast<int16_t>(i), 200});
  hmr2300r::Decoder d(hmr2300r::Format::kBinary);
  std::vector<hmr2300r::DecodedSample> out;
  // Byte by byte: framing must not depend on how reads are chunked.
  for (char c : s) {
    const auto b = static_cast<uint8_t>(c);
    d.feed(&b, 1, out);
  }
  ASSERT_EQ(out.size(), 20u);
  EXPECT_EQ(out[3].counts.x, 0x0D0D);
  EXPECT_EQ(out[3].counts.y, 3);
  EXPECT_EQ(out[15].counts.y, 5);
  EXPECT_EQ(d.stats().dropped_bytes, 13u);  // the reply and the torn frame, nothing else
  EXPECT_EQ(d.stats().frames, 20u);
}

TEST(Hmr2300rDecoder, KeepsAFirstFrameThatLooksLikeTextAndNeverTakesAReplyForOne) {
  // +2 G on all axes is 75 30 75 30 75 30 0D: "u0u0u0" CR. First in a stream, and after the
  // replies that come before one (the rhythm and the line ends decide, not the bytes' looks).
  const std::string plus2 = hmr2300r::encode_binary({30000, 30000, 30000});
  ASSERT_EQ(plus2, "u0u0u0\r");
  auto decode = [](const std::string& s) {
    hmr2300r::Decoder d(hmr2300r::Format::kBinary);
    std::vector<hmr2300r::DecodedSample> out;
    for (char c : s) {  // byte by byte: framing must not depend on how reads are chunked
      const auto b = static_cast<uint8_t>(c);
      d.feed(&b, 1, out);
    }
    return std::make_pair(out, d.stats());
  };
  std::string frames;
  for (int i = 0; i < 5; ++i)
    frames += hmr2300r::encode_binary({100, static_cast<int16_t>(i), 200});
  for (const std::string& before : {std::string(), std::string("BINARY ON\r"),
                                    std::string("OK\rWE OFF\r"), std::string("OK\rID= 00\r")}) {
    const auto [out, st] = decode(before + plus2 + frames);
    ASSERT_EQ(out.size(), 6u) << before;
    EXPECT_EQ(out[0].counts.x, 30000) << before;
    EXPECT_EQ(out[1].counts.y, 0) << before;
    EXPECT_EQ(st.dropped_bytes, before.size()) << before;
  }
  // A six-letter reply after a line end ("WE OFF", "S/R ON", "ID= 00") is never a frame, even in
  // rhythm with the stream after it.
  for (const char* reply : {"WE OFF\r", "S/R ON\r", "AVG ON\r", "ID= 07\r"}) {
    const auto [out, st] = decode(std::string("OK\r") + reply + frames);
    ASSERT_EQ(out.size(), 5u) << reply;
    EXPECT_EQ(out[0].counts.x, 100) << reply;
  }
  // Locked: the reply to a set/reset pulse between two frames is skipped without losing the
  // rhythm, and so is a reply that leaves a frame's tail and itself in rhythm ("..Z CR" "RST" CR).
  const auto [out, st] = decode(frames + "SET\r" + frames + "RST\r" + frames);
  EXPECT_EQ(out.size(), 15u);
  EXPECT_EQ(st.resyncs, 0u);
  EXPECT_EQ(st.lines_skipped, 2u);
  const auto [out2, st2] = decode(frames.substr(frames.size() - 3) + "RST\r" + frames);
  ASSERT_EQ(out2.size(), 5u);
  EXPECT_EQ(out2[0].counts.x, 100);
}

TEST(Hmr2300rDecoder, AcceptsEveryAsciiVariantTheDatasheetLeavesOpen) {
  for (const char* line : {"-02,456  +01,234  -00,234  ", "-02,456   01,234  -00,234  ",
                           "- 2,456    1,234  -   234  ", "-2,456 +1,234 -234"}) {
    const auto c = hmr2300r::parse_ascii_sample(line);
    ASSERT_TRUE(c.has_value()) << line;
    EXPECT_EQ(c->x, -2456) << line;
    EXPECT_EQ(c->y, 1234) << line;
    EXPECT_EQ(c->z, -234) << line;
  }
  EXPECT_FALSE(hmr2300r::parse_ascii_sample("OK").has_value());
  EXPECT_FALSE(hmr2300r::parse_ascii_sample("ID= 00").has_value());
}

// Golden streams written from the datasheet by tests/data/hmr2300r/make_golden.py (independently
// of the C++ codec): the decoder must give exactly the samples listed, whatever the chunking.
// The expected samples: a header of column names and rows of numbers, nothing more (the files
// are the script's, read here without the product's CSV reader).
struct GoldenTable {
  std::vector<std::string> columns;
  std::vector<std::vector<double>> rows;
  size_t column(const std::string& name) const {
    const auto it = std::find(columns.begin(), columns.end(), name);
    if (it == columns.end()) throw std::runtime_error("no column " + name);
    return static_cast<size_t>(it - columns.begin());
  }
};

GoldenTable read_golden(const std::string& path) {
  std::ifstream in(path);
  GoldenTable t;
  std::string line;
  auto cells = [](const std::string& l) {
    std::vector<std::string> out;
    std::stringstream ss(l);
    for (std::string c; std::getline(ss, c, ',');) out.push_back(c);
    return out;
  };
  if (std::getline(in, line)) t.columns = cells(line);
  while (std::getline(in, line)) {
    if (line.empty()) continue;
    std::vector<double> row;
    for (const auto& c : cells(line)) row.push_back(std::stod(c));
    t.rows.push_back(std::move(row));
  }
  return t;
}

class Hmr2300rGolden : public ::testing::TestWithParam<std::tuple<std::string, size_t>> {};

TEST_P(Hmr2300rGolden, DecodesToTheExpectedSamples) {
  const auto& [name, chunk] = GetParam();
  const std::string dir = std::string(HILBENCH_TEST_DATA) + "/hmr2300r/";
  std::ifstream in(dir + name + ".bin", std::ios::binary);
  const std::string bytes((std::istreambuf_iterator<char>(in)), std::istreambuf_iterator<char>());
  ASSERT_FALSE(bytes.empty());
  const GoldenTable table = read_golden(dir + name + ".csv");
  hmr2300r::Decoder dec(name == "binary" ? hmr2300r::Format::kBinary : hmr2300r::Format::kAscii);
  std::vector<hmr2300r::DecodedSample> got;
  for (size_t at = 0; at < bytes.size(); at += chunk)
    dec.feed(reinterpret_cast<const uint8_t*>(bytes.data()) + at,
             std::min(chunk, bytes.size() - at), got);
  ASSERT_EQ(got.size(), table.rows.size()) << name << " in chunks of " << chunk;
  for (size_t i = 0; i < got.size(); ++i) {
    EXPECT_EQ(got[i].counts.x, table.rows[i][table.column("x_counts")]) << i;
    EXPECT_EQ(got[i].counts.y, table.rows[i][table.column("y_counts")]) << i;
    EXPECT_EQ(got[i].counts.z, table.rows[i][table.column("z_counts")]) << i;
    const auto g = hmr2300r::gauss_from_counts(got[i].counts);
    EXPECT_NEAR(g[0], table.rows[i][table.column("x_gauss")], 5e-7) << i;
    EXPECT_NEAR(g[2], table.rows[i][table.column("z_gauss")], 5e-7) << i;
  }
  EXPECT_GT(dec.stats().dropped_bytes, 0u);  // the replies, the torn frame, the garbage
}

INSTANTIATE_TEST_SUITE_P(Streams, Hmr2300rGolden,
                         ::testing::Combine(::testing::Values("binary", "ascii"),
                                            ::testing::Values(size_t{1}, size_t{7}, size_t{64},
                                                              size_t{4096})));

namespace {
// A lockstep clock with the test's thread taking part: replies and timeouts in simulated time.
struct Lockstep {
  core::LockstepClock clock;
  core::Member main{clock, "test"};
};

// Sends one raw command line and returns the reply line (for the protocol-level checks).
std::string raw_command(core::SerialPort& port, core::Clock& clock, const std::string& cmd,
                        double* reply_done_s = nullptr) {
  port.write(cmd + "\r");
  std::string line;
  uint8_t b[64];
  const double until = clock.now_s() + 0.5;
  while (clock.now_s() < until) {
    const size_t n = port.read_until(b, sizeof b, until);
    for (size_t i = 0; i < n; ++i) {
      if (b[i] == '\r') {
        if (reply_done_s) *reply_done_s = clock.now_s();
        return line;
      }
      line += static_cast<char>(b[i]);
    }
  }
  return "(silence)";
}

const auto kField = [](double) { return std::array<double, 3>{0.2, -0.1, 0.45}; };
}  // namespace

TEST(Hmr2300rSimulator, AnswersAsTheDatasheetsCommandTableSays) {
  // Replies as the table prints them with its "_" read as a space (its footnote), e.g.
  // "BINARY_ON¬" = the 10 bytes "BINARY ON" CR.
  Lockstep ls;
  auto& clock = ls.clock;
  hmr2300r::Simulator sim(clock, kField, {});  // factory-fresh: 9600, ASCII, 20/s, ID 00
  sim.start();
  core::SerialPort port(sim.device_path(), 9600, &clock);
  auto cmd = [&](const std::string& c) { return raw_command(port, clock, c); };
  EXPECT_EQ(cmd("*99ID="), "ID= 00");
  EXPECT_EQ(cmd("*00B"), "WE OFF");  // no write enable
  EXPECT_EQ(cmd("*00WE"), "OK");
  EXPECT_EQ(cmd("*00b"), "BINARY ON");  // lower case too
  EXPECT_EQ(cmd("*00WE"), "OK");
  EXPECT_EQ(cmd("*00A"), "ASCII ON");
  EXPECT_EQ(cmd("*00R=77"), "Re-enter");  // no such rate
  EXPECT_EQ(cmd("*00XYZ"), "Re-enter");
  EXPECT_EQ(cmd("*00#"), "SER# 2300R-00417");
  for (const auto& [c, want] : std::vector<std::pair<std::string, std::string>>{{"ZN", "ZERO ON"},
                                                                                {"ZF", "ZERO OFF"},
                                                                                {"ZR", "ZERO ON"},
                                                                                {"ZR", "ZERO OFF"},
                                                                                {"VN", "AVG ON"},
                                                                                {"VF", "AVG OFF"},
                                                                                {"V", "AVG ON"},
                                                                                {"V", "AVG OFF"},
                                                                                {"TF", "S/R OFF"},
                                                                                {"TN", "S/R ON"},
                                                                                {"T", "S/R OFF"},
                                                                                {"T", "S/R ON"},
                                                                                {"D", "OK"},
                                                                                {"SP", "OK"},
                                                                                {"RST", "OK"},
                                                                                {"Y", "OK"},
                                                                                {"N", "OK"}}) {
    EXPECT_EQ(cmd("*00WE"), "OK");
    EXPECT_EQ(cmd("*00" + c), want) << c;
  }
  EXPECT_EQ(cmd("*00]S"), "SET");  // set/reset pulses need no write enable
  EXPECT_EQ(cmd("*00]R"), "RST");
  EXPECT_EQ(cmd("*00]"), "SET");
  EXPECT_EQ(cmd("*00]"), "RST");
  EXPECT_FALSE(cmd("*00F").empty());
  EXPECT_FALSE(cmd("*00H").empty());
  EXPECT_EQ(cmd("*07ID="), "(silence)");  // another unit's ID: not answered
  // The query: 62..72 bytes with its CR (the table's byte count), here for its shortest and
  // longest settings.
  const std::string q1 = cmd("*00Q");
  EXPECT_EQ(q1, "ASCII ON  ID= 00  BAUD= 9600  ZERO OFF  AVG OFF  R=  20  S/R ON");
  for (const char* c : {"*00WE", "*00B", "*00WE", "*00R=154", "*00WE", "*00TF"}) cmd(c);
  const std::string q2 = cmd("*00Q");
  for (const auto& q : {q1, q2}) {
    EXPECT_GE(q.size() + 1, 62u) << q;
    EXPECT_LE(q.size() + 1, 72u) << q;
  }
  // The turnaround and the line: "OK" CR leaves 2 ms after the command's CR has crossed the line
  // and takes 3 byte times; "*00WE" CR itself takes 6 (10 bits a byte at 9600 baud).
  const double sent = clock.now_s();
  double done = 0;
  EXPECT_EQ(raw_command(port, clock, "*00WE", &done), "OK");
  EXPECT_NEAR(done - sent, (6 + 3) * 10.0 / 9600 + 0.002, 1e-9);
  // !BR: "OK" at the old rate, then "BAUD= 19,200" at the new one.
  port.write("*00!BR=F\r");
  std::string got;
  uint8_t b[64];
  while (got.find('\r') == std::string::npos)
    got.append(reinterpret_cast<char*>(b), port.read_until(b, sizeof b, clock.now_s() + 0.5));
  EXPECT_EQ(got.substr(0, 3), "OK\r");
  port.set_baud(19200);
  EXPECT_EQ(raw_command(port, clock, ""), "BAUD= 19,200");  // (a bare CR is "Re-enter", later)
  EXPECT_EQ(cmd("*99ID="), "Re-enter");                     // the reply to that bare CR
  EXPECT_EQ(cmd("*99ID="), "ID= 00");
  port.set_baud(9600);
  EXPECT_EQ(cmd("*99ID="), "(silence)");  // not heard at 9600 any more
  port.set_baud(19200);
  // D: factory settings, volatile; RST: back to what SP stored.
  EXPECT_EQ(cmd("*00WE"), "OK");
  EXPECT_EQ(cmd("*00D"), "OK");
  EXPECT_EQ(cmd("*00Q"), "ASCII ON  ID= 00  BAUD= 19,200  ZERO OFF  AVG OFF  R=  20  S/R ON");
  sim.stop();
}

namespace {
// Plays the unit's side of tests/data/hmr2300r/datasheet_session.txt, a transcript written from
// the datasheet's command table: reads what the host sends and checks it against the next '>'
// line, answers with the '<' lines 2 ms after the command's CR at its own baud rate (a host at
// another rate hears garbage), and streams binary frames for '~'. Not the simulator: the driver is
// checked against the datasheet, not against hilbench's own reading of it.
class TranscriptUnit {
 public:
  TranscriptUnit(core::Clock& clock, const std::string& path) : clock_(clock), pty_(&clock) {
    std::ifstream in(path);
    std::string line;
    while (std::getline(in, line))
      if (!line.empty() && line[0] != '#') script_.push_back(line);
    thread_ = core::Thread(clock, "transcript unit", [this] { play(); });
  }
  ~TranscriptUnit() {
    stop_ = true;
    thread_.join();
  }
  const std::string& path() const { return pty_.slave_path(); }
  std::string error() const {
    std::lock_guard<std::mutex> g(m_);
    return error_;
  }
  size_t done() const { return done_.load(); }
  size_t lines() const { return script_.size(); }
  static std::string text(std::string s) {  // the datasheet's notation: "_" space, "¬" CR
    std::string out;
    for (size_t i = 0; i < s.size(); ++i) {
      if (s.compare(i, 5, "<ESC>") == 0) {
        out += '\x1b';
        i += 4;
      } else if (s.compare(i, 2, "\xC2\xAC") == 0) {  // "¬" in UTF-8
        out += '\r';
        ++i;
      } else {
        out += s[i] == '_' ? ' ' : s[i];
      }
    }
    return out;
  }

 private:
  void fail(const std::string& why) {
    std::lock_guard<std::mutex> g(m_);
    if (error_.empty()) error_ = why;
  }
  // Bytes the host sent, heard only at the unit's own rate.
  void hear(double until) {
    uint8_t b[256];
    const size_t n = pty_.wait_read(clock_, b, sizeof b, until);
    if (n && pty_.line_baud() == baud_) in_.append(reinterpret_cast<char*>(b), n);
  }
  void send(const std::string& s) { pty_.write_all(pty_.as_received(s, baud_), keep_); }
  void play() {
    for (const auto& line : script_) {
      if (stop_ || !error().empty()) return;
      const std::string body = line.substr(2);
      if (line[0] == '>') {
        const std::string want = text(body);
        while (!stop_ && in_.size() < want.size()) hear(core::kNever);
        if (in_.compare(0, want.size(), want) != 0)
          return fail("expected '" + body + "', the host sent '" + in_ + "'");
        in_.erase(0, want.size());
      } else if (line[0] == '<') {
        clock_.sleep_for_s(0.002);
        send(text(body));
      } else if (line[0] == '=') {
        baud_ = std::stoi(body);
      } else if (line[0] == '~') {
        const int n = std::stoi(body);
        for (int k = 0; k < n && !stop_ && in_.empty(); ++k) {
          send(hmr2300r::encode_binary({static_cast<int16_t>(3000 + k), -1500, 6750}));
          const double next = clock_.now_s() + 1.0 / 154;
          while (clock_.now_s() < next && in_.empty()) hear(next);
        }
      }
      done_.fetch_add(1);
    }
  }
  core::Clock& clock_;
  core::PtyPair pty_;
  std::vector<std::string> script_;
  std::string in_;
  int baud_ = 9600;
  std::atomic<bool> stop_{false}, keep_{true};
  std::atomic<size_t> done_{0};
  mutable std::mutex m_;
  std::string error_;
  core::Thread thread_;
};
}  // namespace

TEST(Hmr2300rDriver, BringsAFactoryUnitToTheProfileAndBackAsTheDatasheetTranscriptSays) {
  Lockstep ls;
  auto& clock = ls.clock;
  TranscriptUnit unit(clock, std::string(HILBENCH_TEST_DATA) + "/hmr2300r/datasheet_session.txt");
  ASSERT_GT(unit.lines(), 20u);
  std::vector<hmr2300r::TimedSample> got;
  {
    hmr2300r::Driver drv(unit.path(), 9600, clock, nullptr);
    EXPECT_EQ(drv.identify(), 0);
    EXPECT_EQ(drv.serial_number(), "2300R-00417");
    drv.configure(hmr2300r::Format::kBinary, 154);
    EXPECT_EQ(drv.baud(), 19200);
    drv.start_continuous();
    const double until = clock.now_s() + 1.0;
    while (got.size() < 40 && clock.now_s() < until) drv.poll_until(until, got);
    drv.stop();
    drv.release();
    EXPECT_EQ(drv.baud(), 9600);
  }
  // The unit's last reply was read: let it finish its script (it marks the line after sending).
  const double until = clock.now_s() + 1.0;
  while (unit.done() < unit.lines() && unit.error().empty() && clock.now_s() < until)
    clock.sleep_for_s(0.001);
  EXPECT_EQ(unit.error(), "");
  EXPECT_EQ(unit.done(), unit.lines());
  ASSERT_EQ(got.size(), 40u);
  for (size_t k = 0; k < got.size(); ++k) EXPECT_EQ(got[k].counts.x, 3000 + static_cast<int>(k));
}

TEST(Hmr2300rDriver, ConfiguresAndStreamsFromTheSimulatorOverAPty) {
  Lockstep ls;
  auto& clock = ls.clock;
  hmr2300r::Simulator sim(clock, kField, {});
  sim.start();
  hmr2300r::Driver drv(sim.device_path(), 19200, clock, nullptr);
  EXPECT_EQ(drv.identify(), 0);  // found at 9600, the port's rate tried first
  drv.configure(hmr2300r::Format::kBinary, 154);
  drv.start_continuous();
  std::vector<hmr2300r::TimedSample> got;
  const double until = clock.now_s() + 0.4;
  while (clock.now_s() < until) drv.poll_until(until, got);
  drv.stop();
  ASSERT_NEAR(static_cast<double>(got.size()), 0.4 * 154, 3);
  EXPECT_EQ(got[10].counts.x, 3000);
  EXPECT_EQ(got[10].counts.y, -1500);
  EXPECT_EQ(got[10].counts.z, 6750);
  EXPECT_EQ(drv.stats().dropped_bytes, 0u);
  EXPECT_THROW(drv.configure(hmr2300r::Format::kBinary, 77), hmr2300r::DeviceError);
  sim.stop();
}

TEST(Hmr2300rDriver, ZeroAveragingStoreDefaultsQueryAndSerial) {
  Lockstep ls;
  auto& clock = ls.clock;
  hmr2300r::Simulator sim(clock, kField, {});
  sim.start();
  hmr2300r::Driver drv(sim.device_path(), 9600, clock, nullptr);
  drv.identify();
  EXPECT_EQ(drv.serial_number(), "2300R-00417");
  drv.configure(hmr2300r::Format::kAscii, 20);
  drv.set_zero(true);
  drv.set_averaging(true);
  drv.set_auto_set_reset(false);
  EXPECT_EQ(drv.query_settings(), "ASCII ON  ID= 00  BAUD= 9600  ZERO ON  AVG ON  R=  20  S/R OFF");
  drv.start_continuous();
  std::vector<hmr2300r::TimedSample> got;
  const double until = clock.now_s() + 0.3;
  while (clock.now_s() < until) drv.poll_until(until, got);
  drv.stop();
  ASSERT_GE(got.size(), 3u);
  EXPECT_EQ(got.back().counts.x, 0);  // zeroed at the present field
  EXPECT_EQ(got.back().counts.z, 0);
  // The next command right after ESC: the samples still on the line are drained, not read as
  // its reply (issue 31: "write enable answered '+00,000 +00,000 +00,000'").
  const auto one = drv.read_one();  // polled, in the zeroed, averaged ASCII output
  EXPECT_EQ(one.y, 0);
  drv.set_id(42);
  EXPECT_EQ(drv.identify(), 42);
  drv.store_settings();
  drv.restore_defaults();
  EXPECT_EQ(drv.query_settings(),
            "ASCII ON  ID= 42  BAUD= 9600  ZERO OFF  AVG OFF  R=  20  S/R ON");
  EXPECT_FALSE(drv.software_version().empty());
  EXPECT_FALSE(drv.hardware_version().empty());
  sim.stop();
}

TEST(Hmr2300rDriver, ACommandJustAfterStoppingAFastStreamReadsItsOwnReply) {
  // ASCII at 50/s fills a 19200 line; a sample is always on its way when ESC goes out.
  Lockstep ls;
  auto& clock = ls.clock;
  hmr2300r::Simulator sim(clock, kField, {});
  sim.start();
  hmr2300r::Driver drv(sim.device_path(), 9600, clock, nullptr);
  drv.identify();
  drv.configure(hmr2300r::Format::kAscii, 50);
  for (int round = 0; round < 20; ++round) {
    drv.start_continuous();
    std::vector<hmr2300r::TimedSample> got;
    const double until = clock.now_s() + 0.0137 * (round + 1);
    while (clock.now_s() < until) drv.poll_until(until, got);
    drv.stop();
    EXPECT_EQ(drv.serial_number(), "2300R-00417") << "round " << round;
  }
  sim.stop();
}

TEST(Hmr2300rDriver, ThreeSamplesAfterASetResetPulseAreDiscarded) {
  Lockstep ls;
  auto& clock = ls.clock;
  hmr2300r::Simulator sim(clock, kField, {});
  sim.start();
  std::string raw;
  hmr2300r::Driver drv(sim.device_path(), 9600, clock, [&](const uint8_t* d, size_t n, double) {
    raw.append(reinterpret_cast<const char*>(d), n);
  });
  drv.identify();
  drv.configure(hmr2300r::Format::kBinary, 100);
  drv.set_reset();  // outside the stream: its reply (SET or RST) read
  drv.start_continuous();
  std::vector<hmr2300r::TimedSample> got;
  auto run_s = [&](double s) {
    const double until = clock.now_s() + s;
    while (clock.now_s() < until) drv.poll_until(until, got);
  };
  run_s(0.15);
  const size_t raw_before = raw.size();
  const uint64_t resyncs = drv.stats().resyncs;
  drv.set_reset();  // within the stream: its reply is a line between two frames
  run_s(0.15);
  drv.stop();
  EXPECT_EQ(drv.discarded_after_set_reset(), 6u);
  EXPECT_EQ(drv.stats().resyncs, resyncs);  // the reply line did not cost the rhythm
  EXPECT_GE(drv.stats().lines_skipped, 1u);
  for (const auto& g : got) EXPECT_EQ(g.counts.x, 3000);  // no settling sample got through
  // The device did send them: the raw capture holds three readings 0.25 G off.
  hmr2300r::Decoder dec(hmr2300r::Format::kBinary);
  std::vector<hmr2300r::DecodedSample> all;
  dec.feed(reinterpret_cast<const uint8_t*>(raw.data()) + raw_before, raw.size() - raw_before, all);
  EXPECT_EQ(std::count_if(all.begin(), all.end(),
                          [](const auto& d) { return d.counts.x == 3000 + 3750; }),
            3);
  sim.stop();
}

TEST(Hmr2300rDriver, RatesBeyondTheLineAreRefusedOrLost) {
  Lockstep ls;
  auto& clock = ls.clock;
  hmr2300r::Simulator sim(clock, kField, {});
  sim.start();
  {
    hmr2300r::Driver drv(sim.device_path(), 9600, clock, nullptr);
    drv.identify();
    // ASCII at 100 Hz: 2800 bytes/s; not even 19200 baud carries it intact (datasheet: 50/s).
    EXPECT_THROW(drv.configure(hmr2300r::Format::kAscii, 100), hmr2300r::DeviceError);
    EXPECT_EQ(drv.baud(), 9600);
  }
  // A device set up by hand beyond its line: binary 154/s needs 1078 bytes/s, 9600 baud carries
  // 960. The simulator loses what does not fit.
  core::SerialPort port(sim.device_path(), 9600, &clock);
  for (const char* c : {"*00WE", "*00B", "*00WE", "*00R=154"}) raw_command(port, clock, c);
  port.write("*00C\r");
  hmr2300r::Decoder dec(hmr2300r::Format::kBinary);
  std::vector<hmr2300r::DecodedSample> got;
  uint8_t b[512];
  const double until = clock.now_s() + 3.0;
  while (clock.now_s() < until) dec.feed(b, port.read_until(b, sizeof b, until), got);
  port.write("\x1b");
  // 118 bytes/s too many: the 128-byte buffer is full after ~1.1 s, then ~17 samples/s are lost.
  EXPECT_NEAR(static_cast<double>(sim.samples_lost_to_line()), 1.9 * 17, 4);
  EXPECT_NEAR(static_cast<double>(got.size()), 3 * 960 / 7.0, 3.0);  // 960 bytes/s, 7 a sample
  sim.stop();
}

TEST(Hmr2300rDriver, DeadDeviceIsAClearError) {
  Lockstep ls;
  auto& clock = ls.clock;
  hmr2300r::Simulator sim(clock, [](double) { return std::array<double, 3>{0, 0, 0}; }, {});
  sim.inject_dead(true);
  sim.start();
  hmr2300r::Driver drv(sim.device_path(), 19200, clock, nullptr);
  try {
    drv.identify();
    FAIL() << "expected DeviceError";
  } catch (const hmr2300r::DeviceError& e) {
    EXPECT_NE(std::string(e.what()).find("no reply"), std::string::npos) << e.what();
  }
  sim.stop();
}

TEST(Nmea, RealNeoM8nCaptureDecodesToGpsdFixes) {
  // gpsd regression capture (fixtures/gnss, BSD-2-Clause): every fix against gpsd's TPV of the
  // same time of day (gpsd's replay shifts the date). This receiver sends RMC and VTG before GGA
  // in an epoch, so the speed gpsd reports is the same epoch's RMC: a check of the epoch merging.
  const std::string dir = std::string(HILBENCH_FIXTURES_DIR) + "/gnss/";
  std::ifstream log(dir + "neo-m8n.log");
  ASSERT_TRUE(log.good());
  nmea::Parser p;
  std::vector<bn250::Fix> fixes;
  std::string line;
  while (std::getline(log, line)) {
    if (line.empty() || line[0] == '#') continue;
    line += "\r\n";
    p.feed(reinterpret_cast<const uint8_t*>(line.data()), line.size(), 0, fixes);
  }
  p.flush(fixes);
  std::map<std::string, nlohmann::json> tpv;  // by hh:mm:ss
  std::ifstream chk(dir + "neo-m8n.log.chk");
  while (std::getline(chk, line))
    if (line.rfind("{\"class\":\"TPV\"", 0) == 0) {
      auto j = nlohmann::json::parse(line);
      if (j.contains("altMSL")) tpv[j["time"].get<std::string>().substr(11, 8)] = j;
    }
  EXPECT_EQ(p.stats().bad_checksum, 0u);
  EXPECT_EQ(p.stats().malformed, 0u);
  EXPECT_EQ(p.stats().unknown, 0u);
  EXPECT_EQ(p.stats().of_type("GSV"), 157u);  // 88 GPGSV + 69 GLGSV
  EXPECT_EQ(p.stats().of_type("GSA"), 44u);
  ASSERT_GE(tpv.size(), 20u);
  size_t matched = 0;
  size_t undated = 0;
  for (const auto& f : fixes) {
    if (f.time_utc.size() < 19) {  // the capture starts mid-epoch, before any RMC gave the date
      ++undated;
      continue;
    }
    EXPECT_EQ(f.time_utc.substr(0, 10), "2015-03-18");  // RMC's date
    const auto it = tpv.find(f.time_utc.substr(11, 8));
    if (it == tpv.end()) continue;
    const auto& t = it->second;
    ++matched;
    EXPECT_NEAR(f.lat_deg, t["lat"].get<double>(), 1e-6) << f.time_utc;
    EXPECT_NEAR(f.lon_deg, t["lon"].get<double>(), 1e-6) << f.time_utc;
    EXPECT_NEAR(f.alt_msl_m, t["altMSL"].get<double>(), 0.1) << f.time_utc;
    EXPECT_NEAR(f.alt_hae_m(), t["altHAE"].get<double>(), 0.1) << f.time_utc;
    EXPECT_NEAR(f.speed_mps, t["speed"].get<double>(), 0.0015) << f.time_utc;
    EXPECT_EQ(f.fix_type, t["mode"].get<int>()) << f.time_utc;
    // GSA's DOPs (the epoch's own: they change through the capture) and GSV's satellites.
    EXPECT_GE(f.pdop, f.hdop) << f.time_utc;
    EXPECT_GT(f.vdop, 0.5) << f.time_utc;
    EXPECT_GE(f.sats_in_view, f.num_sats) << f.time_utc;
  }
  EXPECT_LE(undated, 1u);
  EXPECT_EQ(matched, tpv.size());  // every fix gpsd made, made here too
}

TEST(Nmea, Nmea410LayoutsEverySentenceTypeAndTalker) {
  // An NMEA 4.10 epoch as a u-blox M8 with protocol 4.10 sends it (RMC nav status, GSA system ID,
  // GSV signal ID), GGA last; ZDA gives the date, TXT is kept as text.
  nmea::Parser p;
  std::vector<bn250::Fix> fixes;
  std::string s;
  for (const char* body : {
           "GNZDA,082710.00,16,09,2026,00,00",
           "GNRMC,082710.00,A,5109.0262,N,11401.8407,W,0.004,77.52,160926,,,A,V",
           "GNVTG,77.52,T,,M,0.004,N,0.008,K,A",
           "GNGSA,A,3,10,23,16,26,,,,,,,,,1.94,1.18,1.54,1",
           "GNGSA,A,3,77,66,,,,,,,,,,,1.94,1.18,1.54,2",
           "GPGSV,2,1,06,10,64,222,42,16,53,067,45,23,31,159,37,26,43,298,44,1",
           "GPGSV,2,2,06,20,12,038,,27,03,312,,1",
           "GLGSV,1,1,02,66,38,105,31,77,66,045,40,1",
           "GAGSV,1,1,01,02,45,100,33,7",
           "GBGSV,1,1,00,1",
           "GNGLL,5109.0262,N,11401.8407,W,082710.00,A,A",
           "GNTXT,01,01,02,ANTSTATUS=OK",
           "GNGGA,082710.00,5109.0262,N,11401.8407,W,1,06,1.18,1105.0,M,-17.0,M,,",
       })
    s += nmea::sentence(body);
  // A lower-case checksum is accepted; a GSA with a field missing is counted as malformed.
  std::string lower = nmea::sentence("GNTXT,01,01,02,u-blox AG - www.u-blox.com");
  const auto star = lower.find('*');
  for (size_t k = star + 1; k < star + 3; ++k)
    lower[k] = static_cast<char>(std::tolower(static_cast<unsigned char>(lower[k])));
  ASSERT_NE(lower.substr(star),
            nmea::sentence("GNTXT,01,01,02,u-blox AG - www.u-blox.com").substr(star));
  s += lower;
  s += nmea::sentence("GNGSA,A,3,10,23,,,,,,,,,,1.94,1.18,1.54");  // 17 fields
  p.feed(reinterpret_cast<const uint8_t*>(s.data()), s.size(), 0, fixes);
  p.flush(fixes);
  EXPECT_EQ(p.stats().bad_checksum, 0u);
  EXPECT_EQ(p.stats().malformed, 1u);
  ASSERT_EQ(fixes.size(), 1u);
  const auto& f = fixes[0];
  EXPECT_EQ(f.time_utc, "2026-09-16T08:27:10.00Z");
  EXPECT_NEAR(f.lat_deg, 51.150437, 1e-6);
  EXPECT_NEAR(f.lon_deg, -114.030678, 1e-6);
  EXPECT_NEAR(f.alt_msl_m, 1105.0, 1e-9);
  EXPECT_NEAR(f.alt_hae_m(), 1088.0, 1e-9);
  EXPECT_NEAR(f.speed_mps, 0.008 / 3.6, 1e-9);  // VTG's km/h, the finer figure
  EXPECT_NEAR(f.course_deg, 77.52, 1e-9);
  EXPECT_EQ(f.fix_type, 3);
  EXPECT_DOUBLE_EQ(f.pdop, 1.94);
  EXPECT_DOUBLE_EQ(f.vdop, 1.54);
  EXPECT_EQ(f.sats_in_view, 6 + 2 + 1 + 0);
  EXPECT_EQ(f.num_sats, 6);
  ASSERT_EQ(p.texts().size(), 2u);
  EXPECT_EQ(p.texts().front(), "02 ANTSTATUS=OK");
  EXPECT_EQ(p.texts().back(), "02 u-blox AG - www.u-blox.com");
  EXPECT_EQ(p.stats().summary(), "GGA 1, GLL 1, GSA 2, GSV 5, RMC 1, TXT 2, VTG 1, ZDA 1");
}

TEST(Nmea, EpochsAreSplitByTimeTagWhateverTheOrder) {
  // RMC/VTG before GGA (a NEO-M8N), and a receiver that sends only GLL: each epoch keeps its own
  // sentences, and from the second epoch on a fix is out as soon as its last sentence is in.
  nmea::Parser p;
  std::vector<bn250::Fix> fixes;
  auto feed = [&](const std::string& body) {
    const std::string s = nmea::sentence(body);
    p.feed(reinterpret_cast<const uint8_t*>(s.data()), s.size(), 0, fixes);
  };
  feed("GNRMC,100000.00,A,4000.0000,N,11600.0000,E,1.000,90.0,010626,,,A");
  feed("GNGGA,100000.00,4000.0000,N,11600.0000,E,1,10,0.9,50.0,M,-9.6,M,,");
  feed("GNRMC,100001.00,A,4000.0010,N,11600.0000,E,2.000,90.0,010626,,,A");
  ASSERT_EQ(fixes.size(), 1u);  // the first epoch ended by the next time tag
  EXPECT_NEAR(fixes[0].speed_mps, 1.000 * 0.514444, 1e-9);
  feed("GNGGA,100001.00,4000.0010,N,11600.0000,E,1,10,0.9,51.0,M,-9.6,M,,");
  ASSERT_EQ(fixes.size(), 2u);  // GGA ended the first epoch, so it ends this one at once
  EXPECT_NEAR(fixes[1].speed_mps, 2.000 * 0.514444, 1e-9);
  EXPECT_NEAR(fixes[1].alt_msl_m, 51.0, 1e-9);
  EXPECT_EQ(fixes[1].time_utc, "2026-06-01T10:00:01.00Z");
  nmea::Parser gll;
  std::vector<bn250::Fix> g;
  for (const char* b : {"GPGLL,4000.0000,N,11600.0000,E,100000.00,A,A",
                        "GPGLL,4000.0000,N,11600.0000,E,100001.00,V,N"}) {
    const std::string s = nmea::sentence(b);
    gll.feed(reinterpret_cast<const uint8_t*>(s.data()), s.size(), 0, g);
  }
  ASSERT_EQ(g.size(), 2u);
  EXPECT_EQ(g[0].fix_quality, 1);
  EXPECT_EQ(g[1].fix_quality, 0);  // status V: no valid position
}

TEST(Nmea, BadChecksumIsCountedAndNotUsed) {
  nmea::Parser p;
  std::vector<bn250::Fix> fixes;
  std::string s = bn250::epoch_sentences(bn250::Site{}, 0);
  const size_t gga = s.find("GNGGA") + 14;  // a digit of its latitude: corrupt the GGA
  s[gga] = s[gga] == '1' ? '2' : '1';
  s += bn250::epoch_sentences(bn250::Site{}, 1);
  p.feed(reinterpret_cast<const uint8_t*>(s.data()), s.size(), 0, fixes);
  EXPECT_EQ(p.stats().bad_checksum, 1u);
  // Epoch 0 keeps what arrived intact (RMC's position and speed) and has no altitude: the GGA
  // that carried it was not used. Epoch 1 is whole.
  ASSERT_EQ(fixes.size(), 2u);
  EXPECT_NEAR(fixes[0].lat_deg, bn250::Site{}.lat_deg, 1e-7);
  EXPECT_TRUE(std::isnan(fixes[0].alt_msl_m));
  EXPECT_EQ(fixes[0].time_utc, "2026-06-01T08:00:00.00Z");
  EXPECT_NEAR(fixes[1].lat_deg, bn250::Site{}.lat_deg, 1e-7);
  EXPECT_NEAR(fixes[1].alt_msl_m, bn250::Site{}.alt_msl_m, 0.05);
  EXPECT_EQ(fixes[1].time_utc, "2026-06-01T08:00:01.00Z");
}

TEST(Nmea, LineEndsAreFramingAndOnlyBytesOutsideSentencesAreDropped) {
  const std::string clean =
      bn250::epoch_sentences(bn250::Site{}, 0) + bn250::epoch_sentences(bn250::Site{}, 1);
  for (size_t chunk : {size_t{1}, size_t{7}, size_t{300}}) {
    nmea::Parser p;
    std::vector<bn250::Fix> fixes;
    for (size_t at = 0; at < clean.size(); at += chunk)
      p.feed(reinterpret_cast<const uint8_t*>(clean.data()) + at,
             std::min(chunk, clean.size() - at), 0, fixes);
    EXPECT_EQ(p.stats().dropped_bytes, 0u) << "chunk " << chunk;  // CR LF after every sentence
    EXPECT_EQ(p.stats().bytes, clean.size());
    EXPECT_EQ(p.stats().bad_checksum + p.stats().malformed + p.stats().unknown, 0u);
  }
  // Garbage between sentences (3 bytes), a torn sentence ("GNGGA,12": 8 bytes, cut by the next
  // '$'), and one longer than any receiver sends (its 300 bytes up to the line end).
  nmea::Parser p;
  std::vector<bn250::Fix> fixes;
  const std::string body(300, 'A');
  const std::string s = "xyz\r\n$GNGGA,12" + bn250::epoch_sentences(bn250::Site{}, 0) + "$" + body +
                        "\r\n" + bn250::epoch_sentences(bn250::Site{}, 1);
  p.feed(reinterpret_cast<const uint8_t*>(s.data()), s.size(), 0, fixes);
  EXPECT_EQ(p.stats().dropped_bytes, 3u + 8u + 300u);
  EXPECT_EQ(p.stats().bad_checksum, 0u);
  EXPECT_EQ(fixes.size(), 2u);  // both epochs whole: the long line was no part of either
}

TEST(Nmea, AnEpochAfterMidnightHasTheDateItsOwnRmcGives) {
  nmea::Parser p;
  std::vector<bn250::Fix> fixes;
  std::string s;
  for (const char* body : {"GNRMC,235959.00,A,4000.0000,N,11600.0000,E,0.0,,310526,,,A",
                           "GNGGA,235959.00,4000.0000,N,11600.0000,E,1,10,0.9,50.0,M,-9.6,M,,",
                           "GNRMC,000000.00,A,4000.0000,N,11600.0000,E,0.0,,010626,,,A",
                           "GNGGA,000000.00,4000.0000,N,11600.0000,E,1,10,0.9,50.0,M,-9.6,M,,"})
    s += nmea::sentence(body);
  p.feed(reinterpret_cast<const uint8_t*>(s.data()), s.size(), 0, fixes);
  p.flush(fixes);
  ASSERT_EQ(fixes.size(), 2u);
  EXPECT_EQ(fixes[0].time_utc, "2026-05-31T23:59:59.00Z");
  EXPECT_EQ(fixes[1].time_utc, "2026-06-01T00:00:00.00Z");  // not the day before
  EXPECT_EQ(p.date(), "2026-06-01");
}

TEST(Nmea, NumbersReadAsStrtodReadsThem) {
  // The parser's own decimal reader against strtod: short fields on the fast path, a 17-digit
  // one and an exponent through from_chars, junk as no number.
  nmea::Parser p;
  std::vector<bn250::Fix> fixes;
  const std::string s = nmea::sentence(
      "GNGGA,080000.00,3959.43600,N,11618.55800,E,1,12,0.910,1105.0000000000001,M,-1e1,M,,");
  p.feed(reinterpret_cast<const uint8_t*>(s.data()), s.size(), 0, fixes);
  p.flush(fixes);
  ASSERT_EQ(fixes.size(), 1u);
  EXPECT_EQ(fixes[0].lat_deg, 39.0 + std::strtod("59.43600", nullptr) / 60.0);
  EXPECT_EQ(fixes[0].hdop, std::strtod("0.910", nullptr));
  EXPECT_EQ(fixes[0].alt_msl_m, std::strtod("1105.0000000000001", nullptr));
  EXPECT_EQ(fixes[0].geoid_sep_m, -10.0);
  const std::string junk =
      nmea::sentence("GNGGA,080001.00,3959.43600,N,11618.55800,E,1,12,0.9x,inf,M,-,M,,");
  p.feed(reinterpret_cast<const uint8_t*>(junk.data()), junk.size(), 0, fixes);
  p.flush(fixes);
  ASSERT_EQ(fixes.size(), 2u);
  EXPECT_TRUE(std::isnan(fixes[1].hdop));
  EXPECT_TRUE(std::isnan(fixes[1].alt_msl_m));
  EXPECT_TRUE(std::isnan(fixes[1].geoid_sep_m));
}

TEST(Nmea, AChecksumValidSentenceWithAnImpossiblePositionGivesNoPosition) {
  // Found by the fuzzer: "9959.99" was read as a latitude of 100 deg.
  nmea::Parser p;
  std::vector<bn250::Fix> fixes;
  std::string s =
      nmea::sentence("GNGGA,120000.00,9959.99,N,12118.85478,W,1,12,0.91,1147.2,M,-21.3,M,,");
  s += nmea::sentence(
      "GNGGA,120001.00,4404.14063,N,12175.00000,W,1,12,0.91,1147.2,M,-21.3,M,,");  // 75 min
  s += nmea::sentence("GNGGA,120002.00,4404.14063,X,12118.85478,W,1,12,0.91,1147.2,M,-21.3,M,,");
  s += nmea::sentence("GNGGA,120003.00,4404.14063,N,12118.85478,W,1,12,0.91,1147.2,M,-21.3,M,,");
  p.feed(reinterpret_cast<const uint8_t*>(s.data()), s.size(), 0, fixes);
  s = nmea::sentence("GNVTG,,T,,M,0.1,N,0.2,K,A");
  p.feed(reinterpret_cast<const uint8_t*>(s.data()), s.size(), 0, fixes);
  ASSERT_EQ(fixes.size(), 4u);
  EXPECT_TRUE(std::isnan(fixes[0].lat_deg));
  EXPECT_TRUE(std::isnan(fixes[1].lon_deg));
  EXPECT_TRUE(std::isnan(fixes[2].lat_deg));
  EXPECT_NEAR(fixes[3].lat_deg, 44.0690105, 1e-7);
}

TEST(Ubx, RealNeoM8nCaptureDecodesToGpsdFixes) {
  // gpsd regression capture of a NEO-M8N in UBX (fixtures/gnss, BSD-2-Clause): every NAV-PVT fix
  // against gpsd's TPV of the same UTC time (lat/lon 1e-6 deg, altMSL 0.1 m).
  std::ifstream log(std::string(HILBENCH_FIXTURES_DIR) + "/gnss/ublox-neo-m8n.log",
                    std::ios::binary);
  ASSERT_TRUE(log.good());
  const std::string bytes((std::istreambuf_iterator<char>(log)), std::istreambuf_iterator<char>());
  ubx::StreamParser p;
  std::vector<bn250::Fix> fixes;
  p.feed(reinterpret_cast<const uint8_t*>(bytes.data()), bytes.size(), 0, fixes);
  EXPECT_EQ(p.ubx_stats().bad_checksum, 0u);
  EXPECT_EQ(p.ubx_stats().nav_pvt, 24u);
  std::map<std::string, nlohmann::json> tpv;  // by time of day, to the 10 ms the fixes carry
  std::ifstream chk(std::string(HILBENCH_FIXTURES_DIR) + "/gnss/ublox-neo-m8n.log.chk");
  std::string line;
  while (std::getline(chk, line))
    if (line.rfind("{\"class\":\"TPV\"", 0) == 0) {
      auto j = nlohmann::json::parse(line);
      if (j.contains("altMSL") && j.contains("time"))
        tpv[j["time"].get<std::string>().substr(11, 11)] = j;
    }
  ASSERT_GE(tpv.size(), 20u);
  size_t matched = 0;
  for (const auto& f : fixes) {
    const auto it = tpv.find(f.time_utc.substr(11, 11));  // "08:50:01.00"
    if (it == tpv.end()) continue;
    ++matched;
    EXPECT_NEAR(f.lat_deg, it->second["lat"].get<double>(), 1e-6) << f.time_utc;
    EXPECT_NEAR(f.lon_deg, it->second["lon"].get<double>(), 1e-6) << f.time_utc;
    EXPECT_NEAR(f.alt_msl_m, it->second["altMSL"].get<double>(), 0.1) << f.time_utc;
    EXPECT_NEAR(f.alt_hae_m(), it->second["altHAE"].get<double>(), 0.1) << f.time_utc;
  }
  EXPECT_GE(matched, 20u);
}

TEST(Ubx, MixedStreamGarbageAndBadFramesAreCountedAndNeverStopTheRest) {
  std::string payload(28, '\0');  // NAV-POSLLH: lon, lat 1e-7 deg at offsets 4, 8
  const int32_t lat = 440690105, lon = -1213142463;
  for (int i = 0; i < 4; ++i) payload[8 + i] = static_cast<char>((lat >> (8 * i)) & 0xFF);
  for (int i = 0; i < 4; ++i) payload[4 + i] = static_cast<char>((lon >> (8 * i)) & 0xFF);
  std::string bad = ubx::frame(0x01, 0x02, payload);
  bad[10] ^= 0x55;  // corrupt the payload
  std::string s = "\xB5junk" + bad + bn250::epoch_sentences(bn250::Site{}, 0) +
                  "\xB5\x62\xFF\xFF\xFF\xFF" + ubx::frame(0x01, 0x02, payload) +
                  ubx::frame(0x05, 0x01, std::string("\x06\x08", 2));
  ubx::StreamParser p;
  std::vector<bn250::Fix> fixes;
  p.feed(reinterpret_cast<const uint8_t*>(s.data()), s.size(), 0, fixes);
  p.flush(fixes);
  EXPECT_EQ(p.ubx_stats().bad_checksum, 1u);
  EXPECT_EQ(p.ubx_stats().too_long, 1u);
  EXPECT_EQ(p.ubx_stats().ack, 1u);
  EXPECT_EQ(p.nmea_stats().sentences, 10u);  // the NMEA epoch between the frames survives
  ASSERT_EQ(fixes.size(), 2u);  // the good POSLLH, and the NMEA epoch (ended by the flush)
  EXPECT_NEAR(fixes[0].lat_deg, 44.0690105, 1e-7);
  EXPECT_NEAR(fixes[0].lon_deg, -121.3142463, 1e-7);
  EXPECT_NEAR(fixes[1].lat_deg, bn250::Site{}.lat_deg, 1e-7);
}

namespace {
// A site whose receiver makes no error: positions and velocities exact.
bn250::Site exact_site() {
  bn250::Site s;
  s.errors = {0, 0, 0, 60, 0};
  return s;
}

// The UBX frames in a byte stream, checked here with the protocol's own checksum (not the
// product's parser).
struct UbxMessage {
  uint8_t cls, id;
  std::string payload;
};
std::vector<UbxMessage> ubx_frames(const std::string& s) {
  std::vector<UbxMessage> out;
  for (size_t i = 0; i + 8 <= s.size(); ++i) {
    if (static_cast<uint8_t>(s[i]) != 0xB5 || static_cast<uint8_t>(s[i + 1]) != 0x62) continue;
    const size_t len = static_cast<uint8_t>(s[i + 4]) | static_cast<uint8_t>(s[i + 5]) << 8;
    if (i + 8 + len > s.size()) break;
    uint8_t a = 0, b = 0;
    for (size_t k = i + 2; k < i + 6 + len; ++k)
      a = static_cast<uint8_t>(a + static_cast<uint8_t>(s[k])), b = static_cast<uint8_t>(b + a);
    if (a != static_cast<uint8_t>(s[i + 6 + len]) || b != static_cast<uint8_t>(s[i + 7 + len]))
      continue;
    out.push_back(
        {static_cast<uint8_t>(s[i + 2]), static_cast<uint8_t>(s[i + 3]), s.substr(i + 6, len)});
    i += 7 + len;
  }
  return out;
}
uint32_t le32(const std::string& p, size_t at) {
  return static_cast<uint8_t>(p[at]) | static_cast<uint8_t>(p[at + 1]) << 8 |
         static_cast<uint8_t>(p[at + 2]) << 16 |
         static_cast<uint32_t>(static_cast<uint8_t>(p[at + 3])) << 24;
}

// A raw port on a receiver: sends bytes, collects what comes for a while of simulated time.
struct RawReceiverPort {
  core::Clock& clock;
  core::SerialPort port;
  RawReceiverPort(core::Clock& c, const std::string& path, int baud)
      : clock(c), port(path, baud, &c) {}
  std::string exchange(const std::string& send, double for_s) {
    if (!send.empty()) port.write(send);
    std::string got;
    uint8_t b[2048];
    const double until = clock.now_s() + for_s;
    while (clock.now_s() < until)
      got.append(reinterpret_cast<char*>(b), port.read_until(b, sizeof b, until));
    return got;
  }
};
const UbxMessage* find(const std::vector<UbxMessage>& m, uint8_t cls, uint8_t id) {
  for (const auto& x : m)
    if (x.cls == cls && x.id == id) return &x;
  return nullptr;
}
}  // namespace

TEST(Bn250Driver, CfgRateAndCfgPrtAreAcknowledgedAndTheLineCarriesWhatItsBaudAllows) {
  Lockstep ls;
  auto& clock = ls.clock;
  bn250::Simulator sim(clock, exact_site(), 1);
  sim.start();
  bn250::Driver drv(sim.device_path(), 9600, clock, nullptr);
  std::vector<bn250::Fix> fixes;
  drv.configure_rate(10, fixes);
  EXPECT_EQ(drv.ubx_stats().ack, 1u);
  // 10 Hz of RMC, VTG, GGA, GSA, GSV, GLL (~630 bytes an epoch) is 6.6x what 9600 baud carries.
  fixes.clear();
  double t0 = clock.now_s();
  while (clock.now_s() < t0 + 3.0) drv.poll(20, fixes);
  EXPECT_GT(sim.bytes_lost_to_line(), 10'000u);
  drv.set_baud(115200, fixes);  // the port reconfigured: its full buffer is dropped
  EXPECT_EQ(drv.baud(), 115200);
  EXPECT_EQ(sim.baud(), 115200);
  const uint64_t lost = sim.bytes_lost_to_line();
  fixes.clear();
  t0 = clock.now_s();
  while (clock.now_s() < t0 + 3.0) drv.poll(20, fixes);  // 3 simulated seconds
  EXPECT_NEAR(static_cast<double>(fixes.size()), 30.0, 2.0);
  EXPECT_EQ(sim.bytes_lost_to_line(), lost);  // nothing lost at 115200
  // Whole epochs (GSA's 3D fix in each), but for those cut at the switch: the message on the wire
  // finished at 9600, the rest of its epoch dropped with the port's buffer.
  EXPECT_GE(
      std::count_if(fixes.begin(), fixes.end(), [](const auto& f) { return f.fix_type == 3; }),
      static_cast<long>(fixes.size()) - 2);
  EXPECT_THROW(drv.configure_rate(20, fixes),
               bn250::DeviceError);  // beyond the M8's 10 Hz: not sent
  sim.stop();
}

TEST(Bn250Driver, AWrongBaudRateIsGarbageAndAClearError) {
  Lockstep ls;
  auto& clock = ls.clock;
  bn250::Simulator sim(clock, exact_site(), 1);  // powers up at 9600
  sim.start();
  bn250::Driver drv(sim.device_path(), 38400, clock, nullptr);
  std::vector<bn250::Fix> fixes;
  const double t0 = clock.now_s();
  while (clock.now_s() < t0 + 3.0) drv.poll(20, fixes);
  EXPECT_TRUE(fixes.empty());
  EXPECT_EQ(drv.stats().sentences, 0u);
  EXPECT_GT(drv.stats().dropped_bytes, 100u);  // bytes came, none of them NMEA
  try {
    drv.configure_rate(5, fixes);
    FAIL() << "expected DeviceError";
  } catch (const bn250::DeviceError& e) {
    EXPECT_NE(std::string(e.what()).find("at 38400 baud"), std::string::npos) << e.what();
  }
  sim.stop();
}

TEST(Bn250Driver, CfgMsgSwitchesToUbxNavPvt) {
  Lockstep ls;
  auto& clock = ls.clock;
  bn250::Simulator sim(clock, exact_site(), 1);
  sim.start();
  bn250::Driver drv(sim.device_path(), 9600, clock, nullptr);
  std::vector<bn250::Fix> fixes;
  drv.use_ubx(fixes);
  EXPECT_EQ(drv.ubx_stats().ack, 7u);  // NAV-PVT on, six NMEA messages off
  const uint64_t sentences = drv.stats().sentences;
  fixes.clear();
  const double t0 = clock.now_s();
  while (clock.now_s() < t0 + 3.0) drv.poll(20, fixes);
  ASSERT_GE(fixes.size(), 2u);
  EXPECT_LE(drv.stats().sentences, sentences + 6);  // at most the epoch under way when it switched
  const auto& f = fixes.back();
  EXPECT_NEAR(f.lat_deg, bn250::Site{}.lat_deg, 1e-7);
  EXPECT_NEAR(f.alt_hae_m(), bn250::Site{}.alt_msl_m + bn250::Site{}.geoid_sep_m, 1e-3);
  EXPECT_DOUBLE_EQ(f.vn_mps, 0.0);  // NED velocity: only UBX says it
  EXPECT_EQ(f.time_utc.substr(0, 11), "2026-06-01T");
  sim.stop();
}

TEST(Bn250Driver, FindsTheReceiverWhereTheLastRunLeftItAndGivesItBack) {
  // Issue 30: the second unit of a shift opened the receiver at 9600 while the first run had left
  // it at 115200 (a u-blox keeps its port setting until it powers off).
  Lockstep ls;
  auto& clock = ls.clock;
  bn250::Simulator sim(clock, exact_site(), 1);
  sim.start();
  std::vector<bn250::Fix> fixes;
  {
    bn250::Driver first(sim.device_path(), 9600, clock, nullptr);
    first.set_baud(115200, fixes);
    first.configure_rate(5, fixes);
  }  // a run killed before it could give the receiver back
  ASSERT_EQ(sim.baud(), 115200);
  bn250::Driver drv(sim.device_path(), 9600, clock, nullptr);  // the station file says 9600
  EXPECT_EQ(drv.find_baud(fixes), 115200);  // after 9600, where the port was opened
  EXPECT_NE(drv.identify(fixes).find("PROTVER=18.00"), std::string::npos);
  drv.configure_rate(2, fixes);
  drv.release();  // CFG-CFG load: the saved (power-up) configuration, 9600 and 1 Hz
  EXPECT_EQ(sim.baud(), 9600);
  EXPECT_EQ(drv.baud(), 9600);
  fixes.clear();
  const double t0 = clock.now_s();
  while (clock.now_s() < t0 + 3.0) drv.poll(20, fixes);
  EXPECT_NEAR(static_cast<double>(fixes.size()), 3.0, 1.0);  // 1 Hz again
  // Nothing answers at any rate: the rates tried are named.
  sim.inject_dead(true);
  bn250::Driver none(sim.device_path(), 9600, clock, nullptr);
  try {
    none.find_baud(fixes);
    FAIL() << "expected DeviceError";
  } catch (const bn250::DeviceError& e) {
    EXPECT_NE(std::string(e.what()).find("at 9600, 115200, 38400, 57600, 19200, 230400, 4800"),
              std::string::npos)
        << e.what();
  }
  sim.stop();
}

TEST(Bn250Simulator, AnswersWhatUbloxToolsSendLikeAnM8) {
  // u-blox M8 receiver description (UBX-13003221): an empty CFG message polls the configuration
  // (answered, then ACK); MON-VER names the firmware and PROTVER; NAV polls get the solution;
  // CFG-MSG sets each message's rate; outProtoMask switches NMEA off; CFG-RST is not acknowledged.
  Lockstep ls;
  auto& clock = ls.clock;
  bn250::Simulator sim(clock, bn250::Site{}, 1);
  sim.start();
  RawReceiverPort rx(clock, sim.device_path(), 9600);
  auto poll = [&](uint8_t cls, uint8_t id, const std::string& payload = "") {
    return ubx_frames(rx.exchange(ubx::frame(cls, id, payload), 1.2));
  };
  auto acked = [](const std::vector<UbxMessage>& m, uint8_t id) {
    const auto* a = find(m, 0x05, 0x01);
    return a && a->payload == std::string{'\x06', static_cast<char>(id)};
  };
  auto ver = poll(0x0A, 0x04);
  const auto* mv = find(ver, 0x0A, 0x04);
  ASSERT_NE(mv, nullptr);
  EXPECT_EQ(mv->payload.size(), 40u + 30 * 5);
  EXPECT_STREQ(mv->payload.c_str(), "ROM CORE 3.01 (107888)");
  EXPECT_STREQ(mv->payload.c_str() + 30, "00080000");
  EXPECT_STREQ(mv->payload.c_str() + 70, "PROTVER=18.00");
  EXPECT_EQ(find(ver, 0x05, 0x01), nullptr);  // MON is not acknowledged
  for (const uint8_t id : std::vector<uint8_t>{0x00, 0x08, 0x24, 0x3E, 0x17}) {  // PRT, RATE,
                                                                                 // NAV5, GNSS, NMEA
    const auto m = poll(0x06, id);
    const auto* c = find(m, 0x06, id);
    ASSERT_NE(c, nullptr) << int(id);
    EXPECT_TRUE(acked(m, id)) << int(id);
    if (id == 0x00) {
      EXPECT_EQ(le32(c->payload, 8), 9600u);
    } else if (id == 0x08) {
      EXPECT_EQ(c->payload.substr(0, 2), std::string("\xE8\x03", 2));  // 1000 ms
    }
  }
  const auto inf = poll(0x06, 0x02, std::string(1, '\x01'));  // INF for NMEA
  ASSERT_NE(find(inf, 0x06, 0x02), nullptr);
  EXPECT_EQ(find(inf, 0x06, 0x02)->payload.size(), 10u);
  const auto msg = poll(0x06, 0x01, std::string{'\xF0', '\x00'});  // GGA's rates
  ASSERT_NE(find(msg, 0x06, 0x01), nullptr);
  EXPECT_EQ(find(msg, 0x06, 0x01)->payload[3], 1);  // every epoch on UART1
  // NAV polls: the solution with its accuracy estimates (never 0).
  const auto pvt = poll(0x01, 0x07);
  ASSERT_NE(find(pvt, 0x01, 0x07), nullptr);
  const std::string& p = find(pvt, 0x01, 0x07)->payload;
  EXPECT_EQ(p[20], 3);            // 3D fix
  EXPECT_EQ(le32(p, 40), 1200u);  // hAcc, mm
  EXPECT_EQ(le32(p, 44), 2000u);  // vAcc
  EXPECT_EQ(le32(p, 68), 50u);    // sAcc, mm/s
  for (const uint8_t id : std::vector<uint8_t>{0x02, 0x03, 0x04, 0x06, 0x21, 0x35})
    EXPECT_NE(find(poll(0x01, id), 0x01, id), nullptr) << int(id);
  // CFG-MSG NAV-SAT every epoch, UBX only out of UART1: NAV-SAT each second, no NMEA at all.
  EXPECT_TRUE(acked(poll(0x06, 0x01, std::string{'\x01', '\x35', '\x01'}), 0x01));
  std::string prt(20, '\0');
  prt[0] = 1, prt[4] = '\xD0', prt[5] = 0x08, prt[8] = '\x80', prt[9] = 0x25;  // 8N1, 9600
  prt[12] = 0x01, prt[14] = 0x01;                                              // UBX in and out
  EXPECT_TRUE(acked(poll(0x06, 0x00, prt), 0x00));
  rx.exchange("", 1.2);  // the epoch already queued before the change still goes out
  const std::string quiet = rx.exchange("", 3.0);
  EXPECT_EQ(quiet.find("$G"), std::string::npos);  // (a NAV-SAT C/N0 of 36 is a "$" byte)
  int sats = 0;
  for (const auto& m : ubx_frames(quiet)) sats += m.cls == 0x01 && m.id == 0x35;
  EXPECT_EQ(sats, 3);
  // A CFG message it does not model is refused, not acknowledged and ignored.
  const auto nak = poll(0x06, 0x01, std::string{'\x01', '\x32', '\x01'});  // NAV-SBAS
  EXPECT_NE(find(nak, 0x05, 0x00), nullptr);
  // NMEA back on, in and out, then $PUBX polls.
  prt[12] = 0x03, prt[14] = 0x03;
  EXPECT_TRUE(acked(poll(0x06, 0x00, prt), 0x00));
  const std::string pubx = rx.exchange(nmea::sentence("PUBX,00"), 1.2);
  EXPECT_NE(pubx.find("$PUBX,00,"), std::string::npos) << pubx;
  EXPECT_NE(rx.exchange(nmea::sentence("PUBX,04"), 1.2).find("$PUBX,04,"), std::string::npos);
  // CFG-RST, hot start by software reset: no ACK, the saved configuration (NMEA, no NAV-SAT), the
  // banner, no fix for the first second, then a fix again.
  const std::string rst = rx.exchange(ubx::frame(0x06, 0x04, std::string{0, 0, 1, 0}), 2.0);
  EXPECT_EQ(find(ubx_frames(rst), 0x05, 0x01), nullptr);
  EXPECT_NE(rst.find("$GPTXT,01,01,02,u-blox ag - www.u-blox.com"), std::string::npos) << rst;
  EXPECT_NE(rst.find("PROTVER=18.00"), std::string::npos);
  EXPECT_NE(rst.find(",V,"), std::string::npos);  // RMC: no fix yet
  const std::string after = rx.exchange("", 2.0);
  EXPECT_NE(after.find("GNGGA"), std::string::npos);
  EXPECT_EQ(after.find(",V,"), std::string::npos) << after;  // a fix again
  EXPECT_EQ(sim.restarts(), 1u);
  sim.stop();
}

TEST(Ubx, AChecksumValidNavPvtWithImpossibleFieldsGivesNoPositionOrTime) {
  // Found by fuzz_ubx: a NAV-PVT whose latitude field said 214 deg and whose month said 88.
  std::string p = bn250::nav_pvt_payload(bn250::Site{}, 0);
  const int32_t lat = 2140000000;
  for (int i = 0; i < 4; ++i) p[28 + i] = static_cast<char>((lat >> (8 * i)) & 0xFF);
  p[6] = 88;
  const std::string frame = ubx::frame(0x01, 0x07, p);
  ubx::StreamParser parser;
  std::vector<bn250::Fix> fixes;
  parser.feed(reinterpret_cast<const uint8_t*>(frame.data()), frame.size(), 0, fixes);
  ASSERT_EQ(fixes.size(), 1u);
  EXPECT_TRUE(std::isnan(fixes[0].lat_deg));
  EXPECT_NEAR(fixes[0].lon_deg, bn250::Site{}.lon_deg, 1e-7);  // the sane fields are kept
  EXPECT_TRUE(fixes[0].time_utc.empty());
}

TEST(Bn250Simulator, AMovingReceiverReportsItsTrackInNmeaNavPvtAndNavSol) {
  bn250::Site site;
  site.vn_mps = 10, site.ve_mps = 5, site.vu_mps = 0.5;
  const double t = 20;
  const auto pos = bn250::position_at(site, t);
  // 200 m north, 100 m east of the site (WGS84 at 40 deg: 111.03 km per degree of latitude,
  // 85.39 km per degree of longitude).
  EXPECT_NEAR((pos.lat_deg - site.lat_deg) * 111'030, 200, 0.5);
  EXPECT_NEAR((pos.lon_deg - site.lon_deg) * 85'390, 100, 0.5);
  EXPECT_NEAR(pos.alt_msl_m - site.alt_msl_m, 10, 0.05);
  std::string stream = bn250::epoch_sentences(site, t) +
                       ubx::frame(0x01, 0x07, bn250::nav_pvt_payload(site, t)) +
                       ubx::frame(0x01, 0x06, bn250::nav_sol_payload(site, t));
  ubx::StreamParser p;
  std::vector<bn250::Fix> fixes;
  p.feed(reinterpret_cast<const uint8_t*>(stream.data()), stream.size(), 0, fixes);
  p.flush(fixes);
  ASSERT_EQ(fixes.size(), 3u);  // NAV-PVT, NAV-SOL as they arrive; the NMEA epoch at the flush
  for (const auto& f : fixes) {
    EXPECT_NEAR(f.lat_deg, pos.lat_deg, 2e-7);
    EXPECT_NEAR(f.lon_deg, pos.lon_deg, 2e-7);
    EXPECT_NEAR(f.speed_mps, std::hypot(10.0, 5.0), 0.01);
  }
  EXPECT_NEAR(fixes[2].course_deg, std::atan2(5.0, 10.0) * 180 / M_PI, 0.01);  // NMEA
  for (int i = 0; i < 2; ++i) {  // UBX: NED velocity, NAV-SOL's through ECEF
    EXPECT_NEAR(fixes[i].vn_mps, 10, 0.01);
    EXPECT_NEAR(fixes[i].ve_mps, 5, 0.01);
    EXPECT_NEAR(fixes[i].vd_mps, -0.5, 0.01);
  }
  EXPECT_EQ(fixes[0].time_utc, "2026-06-01T08:00:20.00Z");
  EXPECT_EQ(fixes[1].time_utc, fixes[0].time_utc);  // GPS time less the leap seconds
}

TEST(Ubx, NavSolDecodesEcefAndGpsTime) {
  // The first epoch of gpsd's ublox-neo-m8n capture: position from gpsd's TPV, turned to ECEF
  // here with the WGS84 formulas (independently of the GeographicLib code under test); time from
  // the capture's own NAV-PVT (iTOW 291018800 ms, UTC 2017-07-19 08:50:00.8) in GPS week 1958
  // (2017-07-16 is 13706 days after 1980-01-06); gpsd's TPV says leapseconds 18.
  const double lat = -34.9062266, lon = 138.6081199, h = 25.378;
  const double a = 6378137.0, f = 1 / 298.257223563, e2 = f * (2 - f);
  const double phi = lat * M_PI / 180, lam = lon * M_PI / 180;
  const double N = a / std::sqrt(1 - e2 * std::sin(phi) * std::sin(phi));
  const double x = (N + h) * std::cos(phi) * std::cos(lam),
               y = (N + h) * std::cos(phi) * std::sin(lam), z = (N * (1 - e2) + h) * std::sin(phi);
  std::string p(52, '\0');
  auto put = [&](size_t at, int64_t v, int n) {
    for (int k = 0; k < n; ++k) p[at + k] = static_cast<char>((v >> (8 * k)) & 0xFF);
  };
  put(0, 291018800, 4);
  put(8, 1958, 2);
  p[10] = 3, p[11] = 0x0D;
  put(12, std::llround(x * 100), 4), put(16, std::llround(y * 100), 4),
      put(20, std::llround(z * 100), 4);
  put(28, 100, 4);  // 1 m/s along ECEF X
  put(44, 152, 2);
  p[47] = 14;
  const std::string frame = ubx::frame(0x01, 0x06, p);
  ubx::StreamParser parser;
  std::vector<bn250::Fix> fixes;
  parser.feed(reinterpret_cast<const uint8_t*>(frame.data()), frame.size(), 0, fixes);
  ASSERT_EQ(fixes.size(), 1u);
  EXPECT_EQ(parser.ubx_stats().nav_sol, 1u);
  const auto& fx = fixes[0];
  EXPECT_NEAR(fx.lat_deg, lat, 2e-7);  // 1 cm of ECEF rounding
  EXPECT_NEAR(fx.lon_deg, lon, 2e-7);
  EXPECT_NEAR(fx.alt_hae_m(), h, 0.02);
  EXPECT_EQ(fx.time_utc, "2017-07-19T08:50:00.80Z");
  EXPECT_EQ(fx.num_sats, 14);
  EXPECT_EQ(fx.fix_type, 3);
  // ECEF X at this place: east = -sin(lon), north = -sin(lat)cos(lon), up = cos(lat)cos(lon).
  EXPECT_NEAR(fx.ve_mps, -std::sin(lam), 1e-9);
  EXPECT_NEAR(fx.vn_mps, -std::sin(phi) * std::cos(lam), 1e-9);
  EXPECT_NEAR(fx.vd_mps, -std::cos(phi) * std::cos(lam), 1e-9);
}

TEST(SerialPort, AVanishedDeviceNodeIsAnErrorNotSilence) {
  // A USB adapter pulled: udev removes its node. Here a symlink stands for /dev/ttyUSB0.
  core::PtyPair pty;
  const std::string link = ::testing::TempDir() + "/hilbench_ttyUSB_" + std::to_string(::getpid());
  std::remove(link.c_str());
  ASSERT_EQ(::symlink(pty.slave_path().c_str(), link.c_str()), 0);
  core::SerialPort port(link, 9600);
  uint8_t b[16];
  EXPECT_EQ(port.read(b, sizeof b, 10), 0u);  // silence while the node is there
  std::remove(link.c_str());
  try {
    port.read(b, sizeof b, 10);
    FAIL() << "expected core::SerialError";
  } catch (const core::SerialError& e) {
    EXPECT_NE(std::string(e.what()).find("device vanished"), std::string::npos) << e.what();
  }
}

TEST(Bn250Driver, SilenceToCfgRateIsAClearError) {
  Lockstep ls;
  auto& clock = ls.clock;
  bn250::Simulator sim(clock, bn250::Site{}, 1);
  sim.inject_dead(true);
  sim.start();
  bn250::Driver drv(sim.device_path(), 9600, clock, nullptr);
  std::vector<bn250::Fix> fixes;
  try {
    drv.configure_rate(5, fixes);
    FAIL() << "expected DeviceError";
  } catch (const bn250::DeviceError& e) {
    EXPECT_NE(std::string(e.what()).find("no ACK to CFG-RATE 5 Hz"), std::string::npos) << e.what();
  }
  sim.stop();
}

// Two HMR2300Rs on one RS-485 pair: each answers only to its own ID, so polled replies arrive
// whole; in continuous output they talk over each other and arrive as garbage (collisions).
TEST(SharedLine, PolledUnitsAnswerWholeContinuousUnitsCollide) {
  core::LockstepClock clock;
  core::Member main(clock, "test");
  core::SharedLine line(clock, 19200);
  auto field = [](double) { return std::array<double, 3>{0.2, -0.1, 0.45}; };
  hmr2300r::Simulator a(clock, field, {1, "A-1", hmr2300r::Format::kBinary, 154, 19200}, line);
  hmr2300r::Simulator b(clock, field, {2, "B-2", hmr2300r::Format::kBinary, 154, 19200}, line);
  line.start();
  a.start();
  b.start();
  {
    auto port = std::make_shared<core::SerialPort>(line.device_path(), 19200, &clock);
    hmr2300r::Driver da(port, 1, clock, nullptr), db(port, 2, clock, nullptr);
    EXPECT_EQ(da.serial_number(), "A-1");
    EXPECT_EQ(db.serial_number(), "B-2");
    da.configure_polled(hmr2300r::Format::kBinary, 20);
    db.configure_polled(hmr2300r::Format::kBinary, 20);
    std::vector<hmr2300r::TimedSample> got;
    for (int i = 0; i < 10; ++i) {
      da.poll_sample(clock.now_s() + 0.01, got);
      db.poll_sample(clock.now_s() + 0.01, got);
      clock.sleep_for_s(0.05);
    }
    EXPECT_GE(got.size(), 14u);  // the decoder locks after its first frames
    EXPECT_EQ(got.back().counts.x, 3000);
    EXPECT_EQ(line.collisions(), 0u);
    // Both in continuous output at once ("*99C"): their frames collide on the pair.
    port->write("*99C\r");
    uint8_t buf[512];
    size_t n = 0;
    const double until = clock.now_s() + 0.2;
    while (clock.now_s() < until) n += port->read_until(buf, sizeof buf, until);
    EXPECT_GT(n, 100u);
    EXPECT_GT(line.collisions(), 20u);
    port->write("\x1b");
  }
  a.stop();
  b.stop();
  line.stop();
}
