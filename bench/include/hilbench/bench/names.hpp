#pragma once
// Names from outside (a serial a device reports, one a person types or scans) become text in
// records and, for several units on a table, folder names. One place says which are acceptable and
// how one becomes a folder name.
#include <string>

namespace hilbench::bench {

/// Why `serial` cannot be a unit's serial number, or "" when it can: empty or blank, more than 64
/// bytes, not UTF-8, or holding a control, format or separator character (Unicode categories Cc,
/// Cf, Zl, Zp: U+0000-001F, U+007F-009F, U+00AD, U+200B-200F, U+2028-202E, U+2060-206F, U+FEFF
/// and the rest of Cf), named by its code point.
std::string serial_problem(const std::string& serial);

/// The folder name of a unit's serial (serial_problem() empty): '/', '\\' and '%' percent-encoded,
/// and "." or ".." with their dots encoded, so a name is never a path or a climb out of its
/// folder.
std::string folder_name(const std::string& serial);

/// A unit's folder as a manifest names it ("." or "units/NAME"), checked to lie inside its run
/// folder: throws std::runtime_error naming the manifest's value otherwise.
std::string unit_dir_of_manifest(const std::string& dir);

}  // namespace hilbench::bench
