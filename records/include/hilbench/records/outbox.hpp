#pragma once
// Where records go when the database cannot be reached, so a run's record is never lost: one JSON
// file per run in the outbox, written whole (temporary file, fsync, rename) before the run ends,
// and removed only after the database committed it (`hilbench sync`, or the next run).
#include <string>
#include <vector>

#include "hilbench/records/store.hpp"

namespace hilbench::records {

/// The data folder: $XDG_DATA_HOME/hilbench, else ~/.local/share/hilbench.
std::string data_dir();
/// The default database of simulated runs (--sim, demo): data_dir()/simulated.db, apart from
/// production's, so a demo never counts in a station's yield.
std::string default_simulated_database();
/// The default results database: data_dir()/hilbench.db (not relative to the current folder).
std::string default_database();
/// The outbox: $HILBENCH_OUTBOX, else data_dir()/outbox.
std::string outbox_dir();
/// How a database is named in the outbox: an absolute path, or the URI without its password.
std::string target_name(const std::string& where);

/// Puts a record in the outbox for `where`; returns the file.
std::string spool(const std::string& outbox, const std::string& where, const RunRecord& r);

/// What waits in the outbox, without sending it: records meant for `where`, and the others (other
/// databases, or files that are no record).
struct OutboxDepth {
  int mine = 0, others = 0;
};
OutboxDepth outbox_depth(const std::string& outbox, const std::string& where);

struct SyncReport {
  int stored = 0;   // newly committed
  int already = 0;  // the database had them (sent before): removed from the outbox
  int waiting = 0;  // still in the outbox (for another database, or not sent: see error)
  std::vector<std::string> unreadable;  // files that are no record (left in place, named)
  std::string error;                    // why the rest was not sent
};
/// Sends the outbox's records meant for `where` (every record when `any_target`) in batches of
/// up to `batch` runs, one transaction each; a file goes only after its batch committed.
SyncReport sync(const std::string& outbox, const std::string& where, bool any_target = false,
                size_t batch = 200);

/// What became of one run's record.
struct Recorded {
  std::vector<int64_t> row_ids;  // the units' rows (empty when spooled)
  std::string spooled;           // the outbox file, when the database could not be reached
  std::string why;               // and why
  SyncReport drained;            // older records of the outbox sent with it
};
/// Stores the record in `where`; when it cannot be reached, into the outbox. Then sends what
/// the outbox holds for `where`. Throws only when `where` itself is wrong (a bad URI, a newer
/// schema) and the outbox cannot be written either.
Recorded record_or_spool(const std::string& where, const RunRecord& r, const std::string& outbox);

}  // namespace hilbench::records
