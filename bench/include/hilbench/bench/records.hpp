#pragma once
// Production records: every run (whatever its outcome) in the results database (records module:
// SQLite or PostgreSQL) with its unit, station, code version, every measurement and the unit's
// calibration; and a JUnit XML file per run for CI systems.
#include <nlohmann/json.hpp>
#include <string>
#include <vector>

#include "hilbench/records/outbox.hpp"

namespace hilbench::bench {

using records::HistoryRow;
using records::stop_database_waits;

/// One unit's part of a run's record: its name, folder, outcome (empty: the manifest's) and
/// results.json.
struct RecordedUnit {
  std::string unit, dir, outcome, reason;
  nlohmann::json results;
};
/// The record of a run (manifest.json) and its units, with each unit's calibration.json.
records::RunRecord run_record(const nlohmann::json& manifest,
                              const std::vector<RecordedUnit>& units);

/// Sets `manifest["record_sha256"]`: the SHA-256 of each file the record is built from (the run's
/// results.json, each unit's results.json and calibration.json, by their paths in the folder) and
/// of the manifest itself (its JSON, compact, without this field). Called when a run folder is
/// finished (run, analyze, recovery), just before manifest.json is written.
void seal_manifest(const std::string& run_dir, nlohmann::json& manifest);

/// The record of a finished run folder, read back from its files (manifest.json, each unit's
/// results.json and calibration.json): what `hilbench sync --run DIR` sends. Throws for a run
/// still RUNNING, a folder without them, one whose files no longer match the SHA-256 the run
/// wrote (naming the file), an outcome outside the vocabulary or a malformed run_uuid. A check
/// against mistakes, not a signature: anyone can recompute the digests.
records::RunRecord run_record_of_folder(const std::string& run_dir);

/// Stores a one-unit run in the database `db_path` (a file or a postgresql:// URI; the schema
/// made or migrated). Returns the unit's row id (0: the run was stored before). Throws naming the
/// database.
int64_t record_run(const std::string& db_path, const std::string& run_dir,
                   const nlohmann::json& manifest, const nlohmann::json& results);

/// Runs in the database, newest first; unit empty = all units.
std::vector<HistoryRow> run_history(const std::string& db_path, const std::string& unit,
                                    int limit = 50);

/// One unit's part of junit.xml: its serial number and its results.json.
struct JunitSuite {
  std::string unit;
  nlohmann::json results;
};

/// Writes junit.xml as CI systems read it (the Jenkins JUnit schema; docs/records.md): a testsuite
/// per unit with a test case for the run (an <error> when it did not finish: ERROR, ABORTED,
/// INTERRUPTED), one per limit-checked measurement and per calibration gate (a <failure> when
/// outside its limit or failed; an informational gate's failure is <skipped>), an <error> per limit
/// on a measurement the run lacks, a <skipped> per limit for the other kind of run, and a failing
/// "verdict" case for a FAIL that none of those carries. Measurements without a limit are
/// properties.
void write_junit(const std::string& path, const nlohmann::json& manifest,
                 const std::vector<JunitSuite>& suites);

}  // namespace hilbench::bench
