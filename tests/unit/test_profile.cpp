#include <gtest/gtest.h>
#include <sys/stat.h>
#include <unistd.h>

#include <filesystem>
#include <fstream>

#include "hilbench/app/paths.hpp"
#include "hilbench/bench/profile.hpp"
#include "hilbench/bench/simworld.hpp"
#include "hilbench/turntable/sim.hpp"

using namespace hilbench;
using namespace hilbench::bench;

namespace {
std::string write_tmp(const std::string& text) {
  static int n = 0;
  // ctest runs each test in a process of its own, in parallel: names must not collide across them.
  const std::string p = ::testing::TempDir() + "/profile_" + std::to_string(::getpid()) + "_" +
                        std::to_string(n++) + ".yaml";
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

// Both the simulated table and the shipped example of a real one (issue 15: neither shipped
// profile fitted fixtures/tables/example.yaml).
TEST(Profile, ShippedProfilesLoadAndFitTheDefaultAndTheExampleTable) {
  const auto example = load_table_config(app::fixtures_dir() + "/tables/example.yaml");
  for (const char* name : {"acceptance", "calibration", "short"}) {
    const Profile p = load_profile(app::fixtures_dir() + "/profiles/" + name + ".yaml");
    EXPECT_FALSE(p.steps.empty()) << name;
    EXPECT_NO_THROW(check_against_limits(p, turntable::default_table_limits())) << name;
    const auto beyond = limit_violations(p, example);
    EXPECT_TRUE(beyond.empty()) << name << ": " << (beyond.empty() ? "" : beyond.front());
    EXPECT_EQ(p.sha256.size(), 64u);
  }
}

TEST(Profile, ErrorsNameTheLineAndTheField) {
  EXPECT_EQ(error_of("name: x\nsteps:\n  - hold: {duration_s: 1, speed: 3}\n"),
            ":3: hold: unknown key 'speed' (allowed: duration_s)");
  EXPECT_EQ(error_of("name: x\nsteps:\n  - hold: {duration_s: fast}\n"),
            ":3: hold duration_s: expected a number, got 'fast'");
  EXPECT_EQ(
      error_of("name: x\nsteps:\n  - spin: {}\n"),
      ":3: unknown step 'spin' (steps: move, hold, sine, rate, sweep, repeat, sphere_coverage)");
  EXPECT_EQ(
      error_of("name: x\nsensors:\n  hmr2300r: {rate_hz: 77}\nsteps:\n  - hold: {duration_s: 1}\n"),
      ":3: hmr2300r: rate_hz 77 is not one the device offers (10, 20, 25, 30, 40, 50, 60, 100, "
      "123, "
      "154)");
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

// Every axis of a move, a rate step and a sine checked against its own axis's limits: a table whose
// one axis is the tight one (a windowed yaw, a slow roll) refuses the step naming that axis.
TEST(Profile, EachAxisOfEveryStepKindIsCheckedAgainstItsOwnLimits) {
  const char* names[] = {"roll", "pitch", "yaw"};
  for (int a = 0; a < 3; ++a) {
    turntable::TableLimits lim;
    for (auto& l : lim) l = turntable::AxisLimits{-170, 170, false, 200, 400};
    lim[a] = turntable::AxisLimits{-45, 45, false, 20, 40};  // the tight one
    const std::string n = names[a];
    const std::vector<std::pair<std::string, std::string>> steps = {
        {"move: {" + n + "_deg: 60, rate_dps: 10, accel_dps2: 10}", "outside the window"},
        {"move: {" + n + "_deg: 10, rate_dps: 30, accel_dps2: 10}", "deg/s is outside"},
        {"move: {" + n + "_deg: 10, rate_dps: 10, accel_dps2: 50}", "acceleration"},
        {"sine: {axis: " + n + ", amplitude_deg: 10, frequency_hz: 0.5, duration_s: 2}",
         "sine peak rate"},
    };
    for (const auto& [step, said] : steps) {
      const std::string p = write_tmp("name: x\nsteps:\n  - " + step + "\n");
      const auto v = limit_violations(load_profile(p), lim);
      ASSERT_EQ(v.size(), 1u) << n << ": " << step;
      EXPECT_NE(v[0].find(p + ":3: step 1: " + n + ": "), std::string::npos) << v[0];
      EXPECT_NE(v[0].find(said), std::string::npos) << v[0];
    }
  }
}

TEST(Profile, SphereCoverageAttitudesAreNotCorrelated) {
  // Roll and yaw once followed the same golden-angle sequence: every point had roll == yaw.
  const Profile p = load_profile(app::fixtures_dir() + "/profiles/calibration.yaml");
  int equal = 0, moves = 0;
  for (const auto& s : p.steps)
    if (s.kind == Step::Kind::kMove && !s.label.empty()) {
      ++moves;
      if (std::abs(s.target_deg[0] - s.target_deg[2]) < 1.0) ++equal;
    }
  EXPECT_EQ(moves, 60);
  EXPECT_LE(equal, 2);
}

TEST(Profile, RateSweepRepeatAndALimitsFile) {
  const std::string dir = ::testing::TempDir();
  const std::string lim = dir + "/lim_" + std::to_string(::getpid()) + ".yaml";
  std::ofstream(lim) << "limits:\n  - {name: mag_samples_lost, unit: samples, high: 0}\n";
  const std::string p = write_tmp(
      "name: x\n"
      "steps:\n"
      "  - rate: {axis: yaw, rate_dps: 90, duration_s: 2}\n"
      "  - repeat:\n"
      "      count: 3\n"
      "      steps:\n"
      "        - move: {pitch_deg: 10}\n"
      "        - hold: {duration_s: 0.5}\n"
      "  - sweep: {axis: roll, amplitude_deg: 3, f_start_hz: 0.5, f_end_hz: 2, steps: 3, cycles: "
      "2}\n"
      "limits_file: " +
      lim + "\n");
  const Profile prof = load_profile(p);
  ASSERT_EQ(prof.steps.size(), 1u + 6u + 3u);
  EXPECT_EQ(prof.steps[0].kind, Step::Kind::kRate);
  EXPECT_EQ(prof.steps[5].kind, Step::Kind::kMove);
  EXPECT_NEAR(prof.steps[8].frequency_hz, 1.0, 1e-12);  // geometric: 0.5, 1, 2
  EXPECT_NEAR(prof.steps[9].duration_s, 1.0, 1e-12);    // 2 cycles at 2 Hz
  ASSERT_EQ(prof.limits.size(), 1u);
  EXPECT_EQ(prof.limits[0].file, lim);
  EXPECT_NO_THROW(check_against_limits(prof, turntable::default_table_limits()));
}

TEST(Profile, RateOnAWindowedAxisAndARunawayRepeatAreRefused) {
  const Profile prof = load_profile(
      write_tmp("name: x\nsteps:\n  - rate: {axis: pitch, rate_dps: 10, duration_s: 1}\n"));
  try {
    check_against_limits(prof, turntable::default_table_limits());
    FAIL() << "a rate on the pitch axis (window +/-90) was accepted";
  } catch (const ProfileError& e) {
    EXPECT_NE(std::string(e.what()).find(
                  ":3: step 1: pitch: rate mode needs a continuous (slip-ring) axis"),
              std::string::npos)
        << e.what();
  }
  EXPECT_NE(
      error_of(
          "name: x\nsteps:\n  - repeat:\n      count: 10000\n      steps:\n        - repeat:\n"
          "            count: 10000\n            steps:\n              - hold: {duration_s: 1}\n")
          .find("expands to more than 100000 steps"),
      std::string::npos);
}

// Values that would make a run that never ends, or one whose failure would be misleading, are
// refused with their line; so is a profile too big to be one (issue 16, point 2).
TEST(Profile, NonFiniteHugeAndEndlessValuesAreRefusedWithTheirLine) {
  const std::string head = "name: x\nsteps:\n";
  EXPECT_EQ(error_of(head + "  - hold: {duration_s: .inf}\n"),
            ":3: hold duration_s: expected a finite number, got '.inf'");
  EXPECT_EQ(error_of(head + "  - move: {roll_deg: .nan}\n"),
            ":3: move roll_deg: expected a finite number, got '.nan'");
  EXPECT_EQ(error_of(head + "  - move: {roll_deg: 1e300}\n"),
            ":3: move roll_deg: 1e300 is outside [-36000, 36000]");
  EXPECT_EQ(error_of(head + "  - hold: {duration_s: 1e9}\n"),
            ":3: hold duration_s: 1e9 s is more than a day (86400 s); a longer soak is a repeat");
  EXPECT_EQ(error_of(head + "  - repeat:\n      count: 10000\n      steps:\n"
                            "        - hold: {duration_s: 80000}\n"),
            ":3: steps: the profile runs 8e+08 s, more than 7 days");
  std::string flat = head;
  for (int i = 0; i < 100001; ++i) flat += "  - hold: {duration_s: 1}\n";
  EXPECT_EQ(error_of(flat), ":100003: the profile has more than 100000 steps");
  std::string big = head + "  - hold: {duration_s: 1}\n# " + std::string(9 << 20, 'x') + "\n";
  EXPECT_NE(error_of(big).find("more than the 8 MiB a configuration file may have"),
            std::string::npos);
}

// A FIFO (or a device) given as the profile is refused at once instead of blocking the open.
TEST(Profile, AFifoIsRefusedWithoutBlocking) {
  const std::string fifo = ::testing::TempDir() + "/profile_fifo_" + std::to_string(::getpid());
  std::filesystem::remove(fifo);
  ASSERT_EQ(::mkfifo(fifo.c_str(), 0600), 0);
  try {
    load_profile(fifo);
    FAIL() << "a FIFO was read as a profile";
  } catch (const ProfileError& e) {
    EXPECT_EQ(std::string(e.what()), fifo + ": not a regular file");
  }
  std::filesystem::remove(fifo);
}

// Found by fuzzing: a key that is a list or a mapping reached the user as a bare yaml-cpp "bad
// conversion" without the file; now it is a ProfileError with the file and line like any other.
TEST(Profile, AKeyThatIsNoNameIsAnErrorWithItsLine) {
  EXPECT_EQ(error_of("name: x\nsteps:\n  - {[a, b]: 1}\n").substr(0, 4), ":3: ");
  EXPECT_EQ(error_of("name: x\n? {a: 1}\n: 2\nsteps:\n  - hold: {duration_s: 1}\n").substr(0, 4),
            ":2: ");
}

TEST(Profile, InformationalGatesAreKnownGateNames) {
  const std::string p = ::testing::TempDir() + "/gates.yaml";
  std::ofstream(p)
      << "name: g\nsteps:\n  - hold: {duration_s: 1}\ninformational_gates: [sphere_coverage, "
         "coverage]\n";
  try {
    bench::load_profile(p);
    FAIL() << "an unknown gate was taken";
  } catch (const bench::ProfileError& e) {
    EXPECT_NE(std::string(e.what()).find(p + ":4: informational_gates: unknown gate 'coverage'"),
              std::string::npos)
        << e.what();
  }
  std::ofstream(p)
      << "name: g\nsteps:\n  - hold: {duration_s: 1}\ninformational_gates: [sphere_coverage]\n";
  EXPECT_EQ(bench::load_profile(p).informational_gates,
            std::vector<std::string>{"sphere_coverage"});
}
