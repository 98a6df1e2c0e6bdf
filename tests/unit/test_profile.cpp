#include <gtest/gtest.h>

#include <filesystem>
#include <fstream>

#include "hilbench/bench/profile.hpp"
#include "hilbench/core/paths.hpp"
#include "hilbench/turntable/sim.hpp"

using namespace hilbench;
using namespace hilbench::bench;

namespace {
std::string write_tmp(const std::string& text) {
  static int n = 0;
  const std::string p = ::testing::TempDir() + "/profile_" + std::to_string(n++) + ".yaml";
  std::ofstream(p) << text;
  return p;
}
std::string error_of(const std::string& text) {
  const std::string p = write_tmp(text);
  try {
    load_profile(p);
  } catch (const ProfileError& e) {
    return std::string(e.what()).substr(p.size());
  }
  return "no error";
}
}  // namespace

TEST(Profile, ShippedProfilesLoadAndFitTheDefaultTable) {
  for (const char* name : {"acceptance", "calibration", "short"}) {
    const Profile p = load_profile(core::fixtures_dir() + "/profiles/" + name + ".yaml");
    EXPECT_FALSE(p.steps.empty()) << name;
    EXPECT_NO_THROW(check_against_limits(p, turntable::default_table_limits())) << name;
    EXPECT_EQ(p.sha256.size(), 64u);
  }
}

TEST(Profile, ErrorsNameTheLineAndTheField) {
  EXPECT_EQ(error_of("name: x\nsteps:\n  - hold: {duration_s: 1, speed: 3}\n"),
            ":3: hold: unknown key 'speed' (allowed: duration_s)");
  EXPECT_EQ(error_of("name: x\nsteps:\n  - hold: {duration_s: fast}\n"),
            ":3: hold duration_s: expected a number, got 'fast'");
  EXPECT_EQ(error_of("name: x\nsteps:\n  - spin: {}\n"),
            ":3: unknown step 'spin' (steps: move, hold, sine, sphere_coverage)");
  EXPECT_EQ(
      error_of("name: x\nsensors:\n  hmr2300r: {rate_hz: 77}\nsteps:\n  - hold: {duration_s: 1}\n"),
      ":3: hmr2300r rate_hz: 77 is not a device rate (10, 20, 25, 30, 40, 50, 60, 100, 123, 154)");
  EXPECT_EQ(error_of("name: x\nsteps: [\n"), error_of("name: x\nsteps: [\n"));  // syntax errors too
  EXPECT_NE(error_of("name: x\nsteps: [\n").find("YAML syntax"), std::string::npos);
}

TEST(Profile, StepBeyondTheTableIsRefusedWithItsLine) {
  const std::string p = write_tmp(
      "name: x\nsteps:\n  - move: {pitch_deg: 10}\n  - move: {pitch_deg: 100, rate_dps: 20}\n");
  const Profile prof = load_profile(p);
  try {
    check_against_limits(prof, turntable::default_table_limits());
    FAIL() << "expected a refusal";
  } catch (const ProfileError& e) {
    const std::string m = e.what();
    EXPECT_NE(m.find(p + ":4: step 2: pitch: target 100.000 deg is outside the window"),
              std::string::npos)
        << m;
  }
}

TEST(Profile, SphereCoverageAttitudesAreNotCorrelated) {
  // Roll and yaw once followed the same golden-angle sequence: every point had roll == yaw.
  const Profile p = load_profile(core::fixtures_dir() + "/profiles/calibration.yaml");
  int equal = 0, moves = 0;
  for (const auto& s : p.steps)
    if (s.kind == Step::Kind::kMove && !s.label.empty()) {
      ++moves;
      if (std::abs(s.target_deg[0] - s.target_deg[2]) < 1.0) ++equal;
    }
  EXPECT_EQ(moves, 60);
  EXPECT_LE(equal, 2);
}
