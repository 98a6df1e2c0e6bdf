#pragma once
// Errors on files that say why the system refused ("run/table.csv: write failed (No space left on
// device)"), not only that it did.
#include <stdexcept>
#include <string>

#include "hilbench/core/error.hpp"

namespace hilbench::core {

/// "PATH: WHAT (the text of errno)", for the failure of a call that set errno.
Error io_error(const std::string& path, const std::string& what);
/// Throws unless path names a regular file: a FIFO or a device would block the open (or never
/// end), and no signal could end that wait. A missing file passes (its open says so).
void require_regular_file(const std::string& path);
/// A whole regular file's bytes; throws io_error naming it when it cannot be read.
std::string read_file(const std::string& path);
/// Writes `bytes` as the whole of path, checked: written beside it (a hidden .NAME.tmp) and
/// renamed over it, so a reader or a process killed mid-write finds the old file or the new one,
/// never a part. On a full disk a new version that fits in the old one's space is written over it
/// in place (else the old one stays whole). `durable`: on the disk before it returns (the file and
/// its folder fsync'd; no in-place fallback), for what must outlive a power cut. Throws io_error
/// naming path.
void write_file(const std::string& path, const std::string& bytes, bool durable = false);
/// The host's UTC time now, ISO 8601 to the second: 2026-12-17T05:36:09Z.
std::string utc_now();

}  // namespace hilbench::core
