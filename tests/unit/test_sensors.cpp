#include <gtest/gtest.h>

#include <fstream>
#include <map>
#include <nlohmann/json.hpp>
#include <thread>

#include "hilbench/core/paths.hpp"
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
  s += "BINARY_ON\r";  // a command reply mixed into the stream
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

TEST(Hmr2300rDriver, ConfiguresAndStreamsFromTheSimulatorOverAPty) {
  core::SimClock clock(1.0);
  hmr2300r::Simulator sim(clock, [](double) { return std::array<double, 3>{0.2, -0.1, 0.45}; }, {});
  sim.start();
  hmr2300r::Driver drv(sim.device_path(), 19200, clock, nullptr);
  EXPECT_EQ(drv.identify(), 0);
  drv.configure(hmr2300r::Format::kBinary, 154);
  drv.start_continuous();
  std::vector<hmr2300r::TimedSample> got;
  const auto until = std::chrono::steady_clock::now() + std::chrono::milliseconds(400);
  while (std::chrono::steady_clock::now() < until) drv.poll(20, got);
  drv.stop();
  sim.stop();
  ASSERT_GT(got.size(), 40u);  // ~60 at 154 Hz
  EXPECT_EQ(got[10].counts.x, 3000);
  EXPECT_EQ(got[10].counts.y, -1500);
  EXPECT_EQ(got[10].counts.z, 6750);
  EXPECT_EQ(drv.stats().dropped_bytes, 0u);
  EXPECT_THROW(drv.configure(hmr2300r::Format::kBinary, 77), hmr2300r::DeviceError);
}

TEST(Hmr2300rDriver, DeadDeviceIsAClearError) {
  core::SimClock clock(1.0);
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
}

TEST(Nmea, RealNeoM8nCaptureDecodesToGpsdFixes) {
  // gpsd regression capture (fixtures/gnss, BSD-2-Clause): every GGA fix against gpsd's TPV.
  const std::string dir = core::fixtures_dir() + "/gnss/";
  std::ifstream log(dir + "neo-m8n.log");
  ASSERT_TRUE(log.good());
  bn250::NmeaParser p;
  std::vector<bn250::Fix> fixes;
  std::string line;
  while (std::getline(log, line)) {
    if (line.empty() || line[0] == '#') continue;
    line += "\r\n";
    p.feed(reinterpret_cast<const uint8_t*>(line.data()), line.size(), 0, fixes);
  }
  const std::string flush = "$GNGGA,000000.00,,,,,0,00,99.99,,,,,,*";  // ends the last epoch
  std::vector<nlohmann::json> tpv;
  std::ifstream chk(dir + "neo-m8n.log.chk");
  while (std::getline(chk, line))
    if (line.rfind("{\"class\":\"TPV\"", 0) == 0) {
      auto j = nlohmann::json::parse(line);
      if (j.contains("altMSL")) tpv.push_back(j);
    }
  EXPECT_EQ(p.stats().bad_checksum, 0u);
  ASSERT_GE(tpv.size(), 10u);
  ASSERT_GE(fixes.size() + 1, tpv.size());
  for (size_t i = 0; i < std::min(fixes.size(), tpv.size()); ++i) {
    EXPECT_NEAR(fixes[i].lat_deg, tpv[i]["lat"].get<double>(), 1e-6) << i;
    EXPECT_NEAR(fixes[i].lon_deg, tpv[i]["lon"].get<double>(), 1e-6) << i;
    EXPECT_NEAR(fixes[i].alt_msl_m, tpv[i]["altMSL"].get<double>(), 0.1) << i;
    EXPECT_NEAR(fixes[i].alt_hae_m(), tpv[i]["altHAE"].get<double>(), 0.1) << i;
  }
}

TEST(Nmea, BadChecksumIsCountedAndNotUsed) {
  bn250::NmeaParser p;
  std::vector<bn250::Fix> fixes;
  std::string s = bn250::epoch_sentences(bn250::Site{}, 0);
  s[20] = s[20] == '1' ? '2' : '1';  // corrupt the GGA
  s += bn250::epoch_sentences(bn250::Site{}, 1);
  p.feed(reinterpret_cast<const uint8_t*>(s.data()), s.size(), 0, fixes);
  EXPECT_EQ(p.stats().bad_checksum, 1u);
  ASSERT_EQ(fixes.size(), 1u);
  EXPECT_NEAR(fixes[0].lat_deg, bn250::Site{}.lat_deg, 1e-7);
  EXPECT_EQ(fixes[0].time_utc, "2026-06-01T08:00:01.00Z");
}

TEST(Nmea, AChecksumValidSentenceWithAnImpossiblePositionGivesNoPosition) {
  // Found by the fuzzer: "9959.99" was read as a latitude of 100 deg.
  bn250::NmeaParser p;
  std::vector<bn250::Fix> fixes;
  std::string s =
      bn250::nmea_sentence("GNGGA,120000.00,9959.99,N,12118.85478,W,1,12,0.91,1147.2,M,-21.3,M,,");
  s += bn250::nmea_sentence(
      "GNGGA,120001.00,4404.14063,N,12175.00000,W,1,12,0.91,1147.2,M,-21.3,M,,");  // 75 min
  s += bn250::nmea_sentence(
      "GNGGA,120002.00,4404.14063,X,12118.85478,W,1,12,0.91,1147.2,M,-21.3,M,,");
  s += bn250::nmea_sentence(
      "GNGGA,120003.00,4404.14063,N,12118.85478,W,1,12,0.91,1147.2,M,-21.3,M,,");
  p.feed(reinterpret_cast<const uint8_t*>(s.data()), s.size(), 0, fixes);
  s = bn250::nmea_sentence("GNVTG,,T,,M,0.1,N,0.2,K,A");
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
  std::ifstream log(core::fixtures_dir() + "/gnss/ublox-neo-m8n.log", std::ios::binary);
  ASSERT_TRUE(log.good());
  const std::string bytes((std::istreambuf_iterator<char>(log)), std::istreambuf_iterator<char>());
  bn250::GnssStreamParser p;
  std::vector<bn250::Fix> fixes;
  p.feed(reinterpret_cast<const uint8_t*>(bytes.data()), bytes.size(), 0, fixes);
  EXPECT_EQ(p.ubx_stats().bad_checksum, 0u);
  EXPECT_EQ(p.ubx_stats().nav_pvt, 24u);
  std::map<std::string, nlohmann::json> tpv;  // by time of day, to the 10 ms the fixes carry
  std::ifstream chk(core::fixtures_dir() + "/gnss/ublox-neo-m8n.log.chk");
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
  std::string bad = bn250::ubx_frame(0x01, 0x02, payload);
  bad[10] ^= 0x55;  // corrupt the payload
  std::string s = "\xB5junk" + bad + bn250::epoch_sentences(bn250::Site{}, 0) +
                  "\xB5\x62\xFF\xFF\xFF\xFF" + bn250::ubx_frame(0x01, 0x02, payload) +
                  bn250::ubx_frame(0x05, 0x01, std::string("\x06\x08", 2));
  bn250::GnssStreamParser p;
  std::vector<bn250::Fix> fixes;
  p.feed(reinterpret_cast<const uint8_t*>(s.data()), s.size(), 0, fixes);
  EXPECT_EQ(p.ubx_stats().bad_checksum, 1u);
  EXPECT_EQ(p.ubx_stats().too_long, 1u);
  EXPECT_EQ(p.ubx_stats().ack, 1u);
  EXPECT_EQ(p.nmea_stats().sentences, 3u);  // the NMEA epoch between the frames survives
  ASSERT_EQ(fixes.size(), 2u);              // the GGA epoch and the good POSLLH
  EXPECT_NEAR(fixes[1].lat_deg, 44.0690105, 1e-7);
  EXPECT_NEAR(fixes[1].lon_deg, -121.3142463, 1e-7);
}

TEST(Bn250Driver, CfgRateIsAcknowledgedAndTheReceiverFollowsIt) {
  core::SimClock clock(10.0);
  bn250::Simulator sim(clock, bn250::Site{}, 1);
  sim.start();
  bn250::Driver drv(sim.device_path(), 9600, clock, nullptr);
  std::vector<bn250::Fix> fixes;
  drv.configure_rate(10, fixes);
  EXPECT_EQ(drv.ubx_stats().ack, 1u);
  fixes.clear();
  const double t0 = clock.now_s();
  while (clock.now_s() < t0 + 3.0) drv.poll(20, fixes);  // 3 simulated seconds
  EXPECT_NEAR(static_cast<double>(fixes.size()), 30.0, 3.0);
  EXPECT_THROW(drv.configure_rate(20, fixes),
               bn250::DeviceError);  // beyond the M8's 10 Hz: not sent
}

TEST(Bn250Driver, SilenceToCfgRateIsAClearError) {
  core::SimClock clock(1.0);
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
}
