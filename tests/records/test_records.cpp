// The production record on both backends: the same tests against an SQLite file and against the
// suite's own PostgreSQL server (ctest fixture records_pg: tests/records/pg_server.sh; its URI in
// HILBENCH_TEST_PG). Then what is SQLite's own: the migration from the unversioned files, a
// damaged file, and the outbox.
#include <gtest/gtest.h>
#include <sqlite3.h>
#include <sys/resource.h>
#include <unistd.h>

#include <algorithm>
#include <cmath>
#include <csignal>
#include <cstdlib>
#include <filesystem>
#include <fstream>
#include <future>
#include <sstream>

#include "hilbench/records/outbox.hpp"
#include "hilbench/records/stats.hpp"

namespace fs = std::filesystem;
namespace rec = hilbench::records;

namespace {

rec::RunRecord run(const std::string& uuid, const std::string& unit, const std::string& station,
                   const std::string& start, const std::string& outcome,
                   std::vector<std::pair<double, std::string>> residuals) {
  rec::RunRecord r;
  r.run_uuid = rec::name_uuid(uuid);  // the store takes UUIDs only; the name stays in run_dir
  r.station = station;
  r.operator_name = "op";
  r.profile = "tiny";
  r.code_version = "test";
  r.mode = "simulated";
  r.seed = "18446744073709551615";  // 2^64 - 1: seeds are kept whole
  r.start_utc = start;
  r.end_utc = start;
  r.simulated_seconds = 12.5;
  rec::UnitRecord u{unit, "/runs/" + uuid, outcome, outcome == "PASS" ? "" : "why", {}, {}};
  for (const auto& [v, o] : residuals)
    u.measurements.push_back({"cal_residual_rms_pct", "%", o, v, std::nullopt, 2.0, std::nullopt});
  u.measurements.push_back(
      {"mag_rate_hz", "Hz", "UNCHECKED", 154.0, std::nullopt, std::nullopt, std::nullopt});
  r.units.push_back(std::move(u));
  return r;
}

rec::Filter by(std::string rec::Filter::*field, const std::string& value) {
  rec::Filter f;
  f.*field = value;
  return f;
}

std::string temp_db(const char* name);
std::string slurp(const std::string& p);

class Backend : public ::testing::TestWithParam<std::string> {
 protected:
  void SetUp() override {
    if (GetParam() == "sqlite") {
      where_ =
          ::testing::TempDir() + "/records_" + std::to_string(::getpid()) + "_" +
          std::string(::testing::UnitTest::GetInstance()->current_test_info()->name())
              .substr(0,
                      std::string(::testing::UnitTest::GetInstance()->current_test_info()->name())
                          .find('/')) +
          ".db";
      for (const char* ext : {"", "-wal", "-shm"}) fs::remove(where_ + ext);
      return;
    }
    const char* pg = std::getenv("HILBENCH_TEST_PG");
    ASSERT_TRUE(pg && *pg) << "no PostgreSQL server: run through ctest (fixture records_pg)";
    where_ = pg;
    // A clean schema for each test: the tables dropped, the next Store makes them again.
    auto c = rec::connect(where_);
    c->exec(
        "DROP TABLE IF EXISTS calibrations, measurements, runs, units, hilbench_schema CASCADE");
  }
  std::string where_;
};

TEST_P(Backend, HistoryIsNewestFirstFilteredAndARunSentTwiceIsStoredOnce) {
  rec::Store s(where_);
  EXPECT_EQ(s.found_version(), -1);  // a new database: made at this version
  const auto ids =
      s.put({run("u-1", "SN-1", "st-a", "2026-12-01T10:00:00Z", "PASS", {{1.0, "PASS"}}),
             run("u-2", "SN-2", "st-b", "2026-12-02T10:00:00Z", "FAIL", {{2.5, "FAIL"}}),
             run("u-3", "SN-1", "st-b", "2026-12-03T23:59:59Z", "PASS", {{1.2, "PASS"}})});
  ASSERT_EQ(ids.size(), 3u);
  for (const auto& i : ids) EXPECT_EQ(i.size(), 1u);
  // Sent again (a sync after a commit whose answer was lost): nothing new.
  const auto again =
      s.put({run("u-2", "SN-2", "st-b", "2026-12-02T10:00:00Z", "FAIL", {{2.5, "FAIL"}})});
  EXPECT_TRUE(again.front().empty());

  auto uuids = [&](rec::Filter f) {
    std::vector<std::string> v;
    for (const auto& r : s.history(f)) v.push_back(r.run_dir.substr(6));  // "/runs/" + name
    return v;
  };
  EXPECT_EQ(uuids({}), (std::vector<std::string>{"u-3", "u-2", "u-1"}));
  EXPECT_EQ(uuids(by(&rec::Filter::unit, "SN-1")), (std::vector<std::string>{"u-3", "u-1"}));
  EXPECT_EQ(uuids(by(&rec::Filter::station, "st-b")), (std::vector<std::string>{"u-3", "u-2"}));
  EXPECT_EQ(uuids(by(&rec::Filter::outcome, "FAIL")), (std::vector<std::string>{"u-2"}));
  EXPECT_EQ(uuids(by(&rec::Filter::since, "2026-12-02")), (std::vector<std::string>{"u-3", "u-2"}));
  // --until a date: the whole of that day (23:59:59 included).
  EXPECT_EQ(uuids(by(&rec::Filter::until, "2026-12-03")),
            (std::vector<std::string>{"u-3", "u-2", "u-1"}));
  EXPECT_EQ(uuids(by(&rec::Filter::until, "2026-12-02T09:00:00Z")),
            (std::vector<std::string>{"u-1"}));
  EXPECT_EQ(uuids([] {
              rec::Filter f;
              f.limit = 1;
              return f;
            }()),
            (std::vector<std::string>{"u-3"}));
  EXPECT_THROW(s.history(by(&rec::Filter::since, "yesterday")), std::invalid_argument);

  const auto h = s.history(by(&rec::Filter::unit, "SN-2"));
  ASSERT_EQ(h.size(), 1u);
  EXPECT_EQ(h[0].station, "st-b");
  EXPECT_EQ(h[0].outcome, "FAIL");
  EXPECT_EQ(h[0].measurements, 2);
  EXPECT_EQ(h[0].failed, 1);
  EXPECT_EQ(h[0].run_dir, "/runs/u-2");
  const auto seed =
      rec::scalar(s.connection(), "SELECT seed FROM runs WHERE run_dir = '/runs/u-2'");
  EXPECT_EQ(seed.value_or(""), "18446744073709551615");
}

// One batch holding a run twice (an outbox file and a --run folder of the same run): stored once,
// its measurements once (issue 36: the batch's own de-duplication went untested).
TEST_P(Backend, ABatchHoldingARunTwiceStoresItOnce) {
  rec::Store s(where_);
  const auto twice =
      s.put({run("u-4", "SN-4", "st-a", "2026-12-04T10:00:00Z", "PASS", {{1.0, "PASS"}}),
             run("u-4", "SN-4", "st-a", "2026-12-04T10:00:00Z", "PASS", {{1.0, "PASS"}})});
  ASSERT_EQ(twice.size(), 2u);
  EXPECT_EQ(twice[0].size() + twice[1].size(), 1u);
  EXPECT_EQ(rec::scalar(s.connection(), "SELECT COUNT(*) FROM runs").value_or(""), "1");
  EXPECT_EQ(rec::scalar(s.connection(), "SELECT COUNT(*) FROM measurements").value_or(""), "2");
}

TEST_P(Backend, ARecordOutsideTheVocabularyIsRefusedAndNothingOfItsBatchStored) {
  rec::Store s(where_);
  auto bogus = run("b-1", "SN-1", "st-a", "2026-12-01T10:00:00Z", "PASS", {{1.0, "PASS"}});
  bogus.units[0].outcome = "BOGUS";
  auto bad_uuid = run("b-2", "SN-2", "st-a", "2026-12-01T10:00:00Z", "PASS", {});
  bad_uuid.run_uuid = "not-a-uuid";
  auto bad_measurement = run("b-3", "SN-3", "st-a", "2026-12-01T10:00:00Z", "PASS", {{1.0, "OK"}});
  const auto good = run("b-4", "SN-4", "st-a", "2026-12-01T10:00:00Z", "PASS", {});
  const auto refused = [&](const rec::RunRecord& r, const std::string& says) {
    try {
      s.put({good, r});
      ADD_FAILURE() << "stored: " << says;
    } catch (const std::invalid_argument& e) {
      EXPECT_NE(std::string(e.what()).find(says), std::string::npos) << e.what();
    }
  };
  refused(bogus, "outcome 'BOGUS' is not an outcome");
  refused(bad_uuid, "run_uuid 'not-a-uuid' is not a UUID");
  refused(bad_measurement, "measurement cal_residual_rms_pct: outcome 'OK'");
  EXPECT_TRUE(s.history({}).empty());  // the good record of each batch was not stored either
  // What the outbox reads back is held to the same words.
  auto j = rec::to_json(good);
  j["units"][0]["outcome"] = "BOGUS";
  EXPECT_THROW(rec::run_record_from_json(j), std::invalid_argument);
  EXPECT_TRUE(rec::is_uuid(rec::random_uuid()));
  EXPECT_FALSE(rec::is_uuid("0000000-0000-4000-8000-000000000000"));
}

// Numbers worked by hand: values 1.0, 1.2, 1.4 (PASS) and 2.6 (FAIL) against high 2.0.
// mean 1.55, sample sigma sqrt(((.55)^2 + (.35)^2 + (.15)^2 + (1.05)^2) / 3) = sqrt(1.55 / 3)
// = 0.718795288, Cpk (2.0 - 1.55) / (3 sigma) = 0.208682503.
TEST_P(Backend, StatsGiveYieldMeanSigmaAndCpkOverallAndPerStation) {
  rec::Store s(where_);
  s.put({run("a", "SN-1", "st-a", "2026-12-01T01:00:00Z", "PASS", {{1.0, "PASS"}}),
         run("b", "SN-2", "st-a", "2026-12-01T02:00:00Z", "PASS", {{1.2, "PASS"}}),
         run("c", "SN-3", "st-b", "2026-12-01T03:00:00Z", "FAIL", {{2.6, "FAIL"}}),
         run("d", "SN-3", "st-b", "2026-12-01T04:00:00Z", "PASS", {{1.4, "PASS"}})});
  const auto st = rec::measurement_stats(s, "cal_residual_rms_pct", {});
  EXPECT_EQ(st.all.n, 4);
  EXPECT_DOUBLE_EQ(*st.all.yield(), 0.75);
  // First pass per unit: SN-1 yes, SN-2 yes, SN-3 failed its first run.
  EXPECT_NEAR(*st.all.first_pass_yield(), 2.0 / 3.0, 1e-12);
  EXPECT_NEAR(st.all.mean, 1.55, 1e-12);
  EXPECT_NEAR(*st.all.sigma(), 0.718795288, 1e-9);
  EXPECT_DOUBLE_EQ(st.all.min, 1.0);
  EXPECT_DOUBLE_EQ(st.all.max, 2.6);
  // Four values: too few for a capability index (n >= 25), and every format says why.
  EXPECT_FALSE(st.all.cpk());
  EXPECT_FALSE(st.all.ppk());
  EXPECT_EQ(st.all.capability_note(), "n = 4 < 25: too few values for a capability index");
  EXPECT_TRUE(rec::to_json(st)["cpk"].is_null());
  EXPECT_EQ(rec::to_json(st)["capability_note"], st.all.capability_note());
  // The moving range: |1.2 - 1.0|, |2.6 - 1.2|, |1.4 - 2.6| = 0.2, 1.4, 1.2; mean 0.9333.
  EXPECT_NEAR(*st.all.sigma_within(), (0.2 + 1.4 + 1.2) / 3 / 1.128, 1e-12);
  ASSERT_EQ(st.stations.size(), 2u);
  EXPECT_NEAR(st.stations.at("st-a").mean, 1.1, 1e-12);
  EXPECT_DOUBLE_EQ(*st.stations.at("st-b").yield(), 0.5);
  // Filters apply: station b alone.
  const auto b =
      rec::measurement_stats(s, "cal_residual_rms_pct", by(&rec::Filter::station, "st-b"));
  EXPECT_EQ(b.all.n, 2);
  // No limit: no Cpk, and the JSON says null.
  const auto rate = rec::measurement_stats(s, "mag_rate_hz", {});
  EXPECT_FALSE(rate.all.cpk());
  EXPECT_TRUE(rec::to_json(rate)["cpk"].is_null());
  EXPECT_TRUE(rec::to_json(rate)["yield"].is_null());  // nothing was checked
  try {
    rec::measurement_stats(s, "cal_residual", {});
    FAIL() << "an unknown measurement was accepted";
  } catch (const std::invalid_argument& e) {
    EXPECT_NE(std::string(e.what()).find("known: cal_residual_rms_pct, mag_rate_hz"),
              std::string::npos)
        << e.what();
  }
}

// Capability indices a quality engineer accepts (issue 30): Cpk from the within spread (moving
// range / 1.128) and Ppk from the overall, only from 25 values on, and only over values judged
// against one set of limits: two profiles' limits are two groups, never one index.
TEST_P(Backend, CpkAndPpkNeedTwentyFiveValuesJudgedByOneSetOfLimits) {
  rec::Store s(where_);
  std::vector<rec::RunRecord> runs;
  std::vector<double> tiny;
  for (int i = 0; i < 30; ++i) {
    char start[32];
    std::snprintf(start, sizeof start, "2026-12-01T%02d:%02d:00Z", i / 60, i % 60);
    const double v = 1.0 + 0.1 * ((i * 7) % 5) - 0.02 * (i % 3);  // a spread, no trend
    tiny.push_back(v);
    runs.push_back(run(std::string("t").append(std::to_string(i)), "SN-" + std::to_string(i),
                       "st-a", start, "PASS", {{v, "PASS"}}));
  }
  for (int i = 0; i < 5; ++i) {  // another profile, judged against 1.5
    auto r =
        run(std::string("a").append(std::to_string(i)), "SN-A" + std::to_string(i), "st-a",
            "2026-12-02T00:0" + std::to_string(i) + ":00Z", "PASS", {{1.1 + 0.05 * i, "PASS"}});
    r.profile = "acceptance";
    r.units[0].measurements[0].high = 1.5;
    runs.push_back(r);
  }
  s.put(runs);
  const auto st = rec::measurement_stats(s, "cal_residual_rms_pct", {});
  EXPECT_EQ(st.all.n, 35);
  EXPECT_EQ(st.all.limit_sets, 2);
  EXPECT_FALSE(st.all.cpk());  // two sets of limits: never pooled
  EXPECT_NE(st.all.capability_note().find("2 sets of limits"), std::string::npos);
  ASSERT_EQ(st.groups.size(), 2u);
  const auto& g = st.groups[0].profile == "tiny" ? st.groups[0] : st.groups[1];
  const auto& other = st.groups[0].profile == "tiny" ? st.groups[1] : st.groups[0];
  EXPECT_EQ(g.summary.n, 30);
  EXPECT_FALSE(other.summary.cpk());  // 5 values, spread: too few, not "no spread"
  EXPECT_NE(other.summary.capability_note().find("n = 5 < 25"), std::string::npos)
      << other.summary.capability_note();
  // By hand: mean, the sample sigma, the mean moving range / 1.128, and the nearer limit (2.0).
  double mean = 0;
  for (double v : tiny) mean += v / 30;
  double ss = 0, mr = 0;
  for (size_t i = 0; i < tiny.size(); ++i) {
    ss += (tiny[i] - mean) * (tiny[i] - mean);
    if (i) mr += std::abs(tiny[i] - tiny[i - 1]);
  }
  const double sigma = std::sqrt(ss / 29), within = mr / 29 / 1.128;
  ASSERT_TRUE(g.summary.cpk() && g.summary.ppk());
  EXPECT_NEAR(*g.summary.cpk(), (2.0 - mean) / (3 * within), 1e-9);
  EXPECT_NEAR(*g.summary.ppk(), (2.0 - mean) / (3 * sigma), 1e-9);
  // The profile filter gives the one group back as the whole.
  const auto only =
      rec::measurement_stats(s, "cal_residual_rms_pct", by(&rec::Filter::profile, "tiny"));
  EXPECT_EQ(only.all.n, 30);
  EXPECT_NEAR(*only.all.cpk(), *g.summary.cpk(), 1e-12);
}

TEST_P(Backend, TheLatestAcceptedCalibrationOfAUnit) {
  rec::Store s(where_);
  auto with_cal = [](rec::RunRecord r, double offset_x, bool accepted) {
    rec::Calibration c;
    c.method = "truth";
    c.accepted = accepted;
    c.offset = {offset_x, -0.08, 0.05};
    c.matrix = {0.95, -0.05, 0.01, -0.01, 1.03, -0.02, 0.03, 0.004, 0.98};
    c.residual_rms_pct = 1.25;
    c.document = {{"quality", {{"residual_rms", {{"value", 1.25}}}}}};
    r.units[0].calibration = c;
    return r;
  };
  s.put({with_cal(run("c1", "SN-9", "st-a", "2026-12-01T01:00:00Z", "PASS", {}), 0.11, true),
         with_cal(run("c2", "SN-9", "st-a", "2026-12-02T01:00:00Z", "PASS", {}), 0.12, true),
         with_cal(run("c3", "SN-9", "st-a", "2026-12-03T01:00:00Z", "FAIL", {}), 0.50, false)});
  const auto c = s.latest_calibration("SN-9");
  ASSERT_TRUE(c);
  EXPECT_EQ(c->run_uuid, rec::name_uuid("c2"));  // c3 is newer but failed its gates
  EXPECT_DOUBLE_EQ(c->calibration.offset[0], 0.12);
  EXPECT_DOUBLE_EQ(c->calibration.matrix[4], 1.03);  // full precision, as stored
  EXPECT_EQ(c->calibration.document["quality"]["residual_rms"]["value"], 1.25);
  EXPECT_FALSE(s.latest_calibration("SN-0"));
}

TEST_P(Backend, ASchemaFromANewerHilbenchIsRefusedAndLeftAlone) {
  { rec::Store s(where_); }
  rec::connect(where_)->exec(
      "INSERT INTO hilbench_schema(version, applied_utc) VALUES (99, '2030-01-01T00:00:00Z')");
  try {
    rec::Store again(where_);
    FAIL() << "a newer schema was opened";
  } catch (const rec::Unreachable&) {
    FAIL() << "a newer schema is no reason to try later";
  } catch (const std::runtime_error& e) {
    EXPECT_NE(std::string(e.what()).find("schema version 99 is newer than this hilbench's (1)"),
              std::string::npos)
        << e.what();
  }
  auto c = rec::connect(where_);
  EXPECT_EQ(rec::schema_version(*c), 99);
  EXPECT_TRUE(c->has_table("runs"));
}

// ---------------------------------------------------------------- the outbox, the store failing

// Three records waiting for `where`, one of them (unit SN-BAD) one the database will refuse.
// Returns the outbox files in the order sync sends them (by name), with which is the bad one.
struct Waiting {
  std::string outbox;
  std::vector<std::string> files;
  size_t bad = 0;
};
Waiting three_waiting(const std::string& where, const std::string& name) {
  Waiting w{::testing::TempDir() + "/outbox_" + name + "_" + std::to_string(::getpid()), {}, 0};
  fs::remove_all(w.outbox);
  for (const char* unit : {"SN-OK1", "SN-BAD", "SN-OK2"})
    rec::spool(w.outbox, where,
               run(std::string(name).append("-").append(unit), unit, "st", "2026-12-01T00:00:00Z",
                   "PASS", {{1.0, "PASS"}}));
  for (const auto& e : fs::directory_iterator(w.outbox)) w.files.push_back(e.path().string());
  std::sort(w.files.begin(), w.files.end());
  for (size_t i = 0; i < w.files.size(); ++i)
    if (slurp(w.files[i]).find("SN-BAD") != std::string::npos) w.bad = i;
  return w;
}

size_t still_there(const Waiting& w) {
  return static_cast<size_t>(
      std::count_if(w.files.begin(), w.files.end(), [](const auto& f) { return fs::exists(f); }));
}

// A database that connects and then refuses a record (here a trigger: a constraint error) keeps
// every record of the failed transaction in the outbox, counted as waiting; what committed before
// it is stored and its files gone. Mutation M-outbox-remove-early (tests/mutation/) breaks this.
TEST_P(Backend, TheOutboxKeepsWhatAStoreRefusesAfterConnectingAndCountsItWaiting) {
  const Waiting w = three_waiting(where_, "refuse");
  {
    rec::Store s(where_);  // the schema there: the failure comes after connecting
    if (GetParam() == "sqlite") {
      s.connection().exec(
          "CREATE TRIGGER refuse_bad BEFORE INSERT ON runs WHEN NEW.unit = 'SN-BAD' "
          "BEGIN SELECT RAISE(ABORT, 'refused by the test''s trigger'); END");
    } else {
      s.connection().exec(
          "CREATE FUNCTION refuse_bad() RETURNS trigger LANGUAGE plpgsql AS $f$ BEGIN "
          "IF NEW.unit = 'SN-BAD' THEN RAISE EXCEPTION 'refused by the test''s trigger' "
          "USING ERRCODE = '23514'; END IF; RETURN NEW; END $f$; "
          "CREATE TRIGGER refuse_bad BEFORE INSERT ON runs FOR EACH ROW "
          "EXECUTE FUNCTION refuse_bad()");
    }
  }
  // All three in one transaction: nothing stored, all three kept.
  const auto whole = rec::sync(w.outbox, where_);
  EXPECT_NE(whole.error.find("refused by the test's trigger"), std::string::npos) << whole.error;
  EXPECT_EQ(whole.stored, 0);
  EXPECT_EQ(whole.waiting, 3);
  EXPECT_EQ(still_there(w), 3u);
  // One per transaction: those before the refused one are stored, it and those after it wait.
  const auto one_by_one = rec::sync(w.outbox, where_, false, 1);
  EXPECT_FALSE(one_by_one.error.empty());
  EXPECT_EQ(one_by_one.stored, static_cast<int>(w.bad));
  EXPECT_EQ(one_by_one.waiting, static_cast<int>(3 - w.bad));
  for (size_t i = 0; i < w.files.size(); ++i)
    EXPECT_EQ(fs::exists(w.files[i]), i >= w.bad) << w.files[i];
  {
    rec::Store s(where_);
    EXPECT_EQ(s.history({}).size(), w.bad);
    s.connection().exec("DROP TRIGGER refuse_bad" +
                        std::string(GetParam() == "sqlite" ? "" : " ON runs"));
  }
  const auto later = rec::sync(w.outbox, where_);
  EXPECT_TRUE(later.error.empty()) << later.error;
  EXPECT_EQ(later.stored, static_cast<int>(3 - w.bad));
  EXPECT_EQ(later.waiting, 0);
  EXPECT_TRUE(fs::is_empty(w.outbox));
  EXPECT_EQ(rec::Store(where_).history({}).size(), 3u);
}

// Another station holding the runs table past the statement timeout (the URI's own, here 0.5 s;
// 300 s by default): "try later", every record kept.
class PostgresOnly : public Backend {};

TEST_P(PostgresOnly, ATableLockedPastTheStatementTimeoutKeepsEveryRecordWaiting) {
  const std::string where = where_ + "&options=-c%20statement_timeout%3D500";
  rec::Store(where).history({});  // the schema made
  const Waiting w = three_waiting(where, "locked");
  auto holder = rec::connect(where_);
  holder->exec("BEGIN; LOCK TABLE runs IN EXCLUSIVE MODE");
  const auto locked = rec::sync(w.outbox, where);
  EXPECT_NE(locked.error.find("statement timeout"), std::string::npos) << locked.error;
  EXPECT_EQ(locked.stored, 0);
  EXPECT_EQ(locked.waiting, 3);
  EXPECT_EQ(still_there(w), 3u);
  holder->exec("ROLLBACK");
  const auto later = rec::sync(w.outbox, where);
  EXPECT_EQ(later.stored, 3);
  EXPECT_TRUE(fs::is_empty(w.outbox));
}

INSTANTIATE_TEST_SUITE_P(Records, Backend, ::testing::Values("sqlite", "postgresql"),
                         [](const auto& param_info) { return param_info.param; });
// SQLite's lock held: RecordsOutbox.ALockHeldUntilAStopSignalKeepsEveryRecordWaiting.
INSTANTIATE_TEST_SUITE_P(Records, PostgresOnly, ::testing::Values("postgresql"),
                         [](const auto& param_info) { return param_info.param; });

// ---------------------------------------------------------------- SQLite's own

std::string temp_db(const char* name) {
  const std::string p =
      ::testing::TempDir() + "/" + name + "_" + std::to_string(::getpid()) + ".db";
  for (const char* ext : {"", "-wal", "-shm"}) fs::remove(p + ext);
  return p;
}

std::string slurp(const std::string& p) {
  std::ifstream in(p, std::ios::binary);
  std::stringstream ss;
  ss << in.rdbuf();
  return ss.str();
}

// The schema as hilbench wrote it before versions (commit b01d7db's records.cpp), with two runs.
TEST(RecordsSqlite, AFileFromBeforeSchemaVersionsIsMigratedWithEveryRowKept) {
  const std::string db = temp_db("v0");
  {
    sqlite3* h = nullptr;
    ASSERT_EQ(sqlite3_open(db.c_str(), &h), SQLITE_OK);
    const char* v0 = R"sql(
PRAGMA journal_mode = WAL;
CREATE TABLE units (serial TEXT PRIMARY KEY, first_seen_utc TEXT NOT NULL);
CREATE TABLE runs (id INTEGER PRIMARY KEY, run_dir TEXT NOT NULL UNIQUE,
  unit TEXT NOT NULL REFERENCES units(serial), station TEXT, operator TEXT, profile TEXT,
  profile_sha256 TEXT, code_version TEXT, seed INTEGER, mode TEXT, start_utc TEXT, end_utc TEXT,
  simulated_seconds REAL, outcome TEXT NOT NULL, reason TEXT);
CREATE TABLE measurements (run_id INTEGER NOT NULL REFERENCES runs(id), name TEXT NOT NULL,
  value REAL, unit TEXT, low REAL, high REAL, marginal REAL, outcome TEXT, PRIMARY KEY (run_id, name));
CREATE INDEX runs_by_unit ON runs(unit, start_utc);
INSERT INTO units VALUES ('SN-OLD', '2026-11-01T08:00:00Z');
INSERT INTO runs VALUES (7, '/data/runs/a', 'SN-OLD', 'st-1', 'ann', 'acceptance', 'abc', 'v0.9', 5,
  'simulated', '2026-11-01T08:00:00Z', '2026-11-01T08:01:00Z', 60.5, 'PASS', '');
INSERT INTO runs VALUES (9, '/data/runs/b', 'SN-OLD', 'st-1', 'ann', 'acceptance', 'abc', 'v0.9', 6,
  'simulated', '2026-11-02T08:00:00Z', '2026-11-02T08:01:00Z', 60.5, 'FAIL', 'too noisy');
INSERT INTO measurements VALUES (7, 'cal_residual_rms_pct', 1.25, '%', NULL, 2.0, NULL, 'PASS');
INSERT INTO measurements VALUES (9, 'cal_residual_rms_pct', 2.75, '%', NULL, 2.0, NULL, 'FAIL');
)sql";
    ASSERT_EQ(sqlite3_exec(h, v0, nullptr, nullptr, nullptr), SQLITE_OK);
    sqlite3_close(h);
  }
  rec::Store s(db);
  EXPECT_EQ(s.found_version(), 0);
  EXPECT_EQ(rec::schema_version(s.connection()), rec::kSchemaVersion);
  const auto h = s.history({});
  ASSERT_EQ(h.size(), 2u);
  EXPECT_EQ(h[0].id, 9);  // ids kept
  EXPECT_EQ(h[0].reason, "too noisy");
  EXPECT_EQ(h[1].id, 7);
  EXPECT_EQ(h[1].run_uuid, rec::name_uuid("/data/runs/a"));  // named by its folder
  EXPECT_EQ(h[0].failed, 1);
  const auto st = rec::measurement_stats(s, "cal_residual_rms_pct", {});
  EXPECT_EQ(st.all.n, 2);
  EXPECT_DOUBLE_EQ(st.all.mean, 2.0);
  EXPECT_EQ(rec::scalar(s.connection(), "SELECT seed FROM runs WHERE id = 9").value_or(""), "6");
  // And the migrated file takes new runs.
  EXPECT_EQ(
      s.put({run("new", "SN-NEW", "st-2", "2026-12-01T00:00:00Z", "PASS", {})}).front().size(), 1u);
}

TEST(RecordsSqlite, ADamagedFileIsNamedAndNeverOverwritten) {
  const std::string db = temp_db("damaged");
  {
    rec::Store s(db);
    s.put({run("x", "SN-1", "st", "2026-12-01T00:00:00Z", "PASS", {{1.0, "PASS"}})});
    s.connection().exec("PRAGMA wal_checkpoint(TRUNCATE)");
  }
  // Garbage over the pages after the header: the file is no longer a whole database.
  std::string bytes = slurp(db);
  ASSERT_GT(bytes.size(), 4096u);
  for (size_t i = 100; i < bytes.size(); ++i) bytes[i] = static_cast<char>(0xA5);
  std::ofstream(db, std::ios::binary | std::ios::trunc) << bytes;
  try {
    rec::Store s(db);
    s.history({});
    FAIL() << "a damaged file was read";
  } catch (const rec::Unreachable& e) {
    EXPECT_NE(std::string(e.what()).find("damaged database"), std::string::npos) << e.what();
    EXPECT_NE(std::string(e.what()).find("integrity_check"), std::string::npos) << e.what();
  }
  EXPECT_EQ(slurp(db), bytes);  // not a byte changed
}

TEST(RecordsOutbox, ARecordTheDatabaseCannotTakeWaitsInTheOutboxUntilSync) {
  const std::string outbox = ::testing::TempDir() + "/outbox_" + std::to_string(::getpid());
  fs::remove_all(outbox);
  // A server that is not there: a socket folder with no server in it.
  const std::string down = "postgresql:///hilbench?host=/nonexistent-hilbench&connect_timeout=2";
  const auto r = run("sp-1", "SN-1", "st", "2026-12-01T00:00:00Z", "PASS", {{1.0, "PASS"}});
  const auto got = rec::record_or_spool(down, r, outbox);
  EXPECT_TRUE(got.row_ids.empty());
  ASSERT_FALSE(got.spooled.empty());
  EXPECT_NE(got.why.find("cannot connect"), std::string::npos) << got.why;
  EXPECT_TRUE(fs::exists(got.spooled));
  // Still down: sync says why and keeps it.
  const auto failed = rec::sync(outbox, down);
  EXPECT_EQ(failed.stored, 0);
  EXPECT_EQ(failed.waiting, 1);
  EXPECT_FALSE(failed.error.empty());
  EXPECT_TRUE(fs::exists(got.spooled));
  // Another database's record stays where it is; --any-target sends it there.
  const std::string db = temp_db("outbox");
  EXPECT_EQ(rec::sync(outbox, db).waiting, 1);
  const auto sent = rec::sync(outbox, db, true);
  EXPECT_EQ(sent.stored, 1);
  EXPECT_FALSE(fs::exists(got.spooled));
  rec::Store s(db);
  EXPECT_EQ(s.history({}).size(), 1u);
  // The next record for a reachable database takes the waiting ones with it.
  rec::spool(outbox, db, run("sp-2", "SN-2", "st", "2026-12-02T00:00:00Z", "PASS", {}));
  rec::spool(outbox, db, run("sp-1", "SN-1", "st", "2026-12-01T00:00:00Z", "PASS", {}));  // again
  const auto next = rec::record_or_spool(
      db, run("sp-3", "SN-3", "st", "2026-12-03T00:00:00Z", "PASS", {}), outbox);
  EXPECT_EQ(next.row_ids.size(), 1u);
  EXPECT_EQ(next.drained.stored, 1);
  EXPECT_EQ(next.drained.already, 1);
  EXPECT_EQ(s.history({}).size(), 3u);
  EXPECT_TRUE(fs::is_empty(outbox));
}

// The disk full after connecting (here the file-size limit at 0: every write fails as on a full
// disk): the record waits in the outbox.
TEST(RecordsOutbox, ADiskFullAfterConnectingKeepsEveryRecordWaiting) {
  const std::string db = temp_db("full");
  auto open = rec::connect(db);  // keeps -wal and -shm in place, so connecting writes nothing
  rec::Store(db).history({});
  const Waiting w = three_waiting(db, "full");
  struct rlimit was {};
  ASSERT_EQ(::getrlimit(RLIMIT_FSIZE, &was), 0);
  auto* old = std::signal(SIGXFSZ, SIG_IGN);
  struct rlimit none = was;
  none.rlim_cur = 0;
  ASSERT_EQ(::setrlimit(RLIMIT_FSIZE, &none), 0);
  const auto full = rec::sync(w.outbox, db, false, 1);
  ::setrlimit(RLIMIT_FSIZE, &was);
  std::signal(SIGXFSZ, old);
  EXPECT_NE(full.error.find("disk I/O error"), std::string::npos) << full.error;
  EXPECT_EQ(full.stored, 0);
  EXPECT_EQ(full.waiting, 3);
  EXPECT_EQ(still_there(w), 3u);
  EXPECT_EQ(rec::sync(w.outbox, db).stored, 3);
  EXPECT_TRUE(fs::is_empty(w.outbox));
}

// Another process holding the write lock: the wait (5 minutes at most) is given up at a stop
// signal, and every record waits. The signal is sent until sync returns: the first may come
// before the wait began.
TEST(RecordsOutbox, ALockHeldUntilAStopSignalKeepsEveryRecordWaiting) {
  const std::string db = temp_db("held");
  rec::Store(db).history({});
  const Waiting w = three_waiting(db, "held");
  auto holder = rec::connect(db);
  holder->exec("BEGIN IMMEDIATE");
  auto result = std::async(std::launch::async, [&] { return rec::sync(w.outbox, db); });
  while (result.wait_for(std::chrono::milliseconds(20)) != std::future_status::ready)
    rec::stop_database_waits();
  const auto held = result.get();
  EXPECT_NE(held.error.find("locked by another process"), std::string::npos) << held.error;
  EXPECT_NE(held.error.find("stop signal"), std::string::npos) << held.error;
  EXPECT_EQ(held.stored, 0);
  EXPECT_EQ(held.waiting, 3);
  EXPECT_EQ(still_there(w), 3u);
  holder->exec("ROLLBACK");
  EXPECT_EQ(rec::sync(w.outbox, db).stored, 3);
  EXPECT_TRUE(fs::is_empty(w.outbox));
}

TEST(RecordsUri, APasswordIsNeverShownOrStored) {
  EXPECT_EQ(rec::redacted("postgresql://ann:s3cret@db.line3:5433/hilbench"),
            "postgresql://ann@db.line3:5433/hilbench");
  EXPECT_EQ(rec::redacted("postgresql:///hilbench?host=/run/pg&password=s3cret&user=ann"),
            "postgresql:///hilbench?host=/run/pg&user=ann");
  EXPECT_EQ(rec::redacted("postgresql:///hilbench?password=s3cret"), "postgresql:///hilbench");
  try {
    rec::connect("postgresql://ann:s3cret@127.0.0.1:1/hilbench");
    FAIL() << "connected to port 1";
  } catch (const rec::Unreachable& e) {
    const std::string w = e.what();
    EXPECT_EQ(w.find("s3cret"), std::string::npos) << w;
    EXPECT_NE(w.find("postgresql://ann@127.0.0.1:1/hilbench: cannot connect"), std::string::npos)
        << w;
    EXPECT_NE(w.find("pg_isready"), std::string::npos) << w;
  }
  EXPECT_THROW(rec::connect("postgresql://[::1"), std::runtime_error);
}

}  // namespace
