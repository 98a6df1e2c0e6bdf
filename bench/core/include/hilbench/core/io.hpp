#pragma once
// Errors on files that say why the system refused ("run/table.csv: write failed (No space left on
// device)"), not only that it did.
#include <stdexcept>
#include <string>

namespace hilbench::core {

/// "PATH: WHAT (the text of errno)", for the failure of a call that set errno.
std::runtime_error io_error(const std::string& path, const std::string& what);
/// A whole file's bytes; throws io_error naming it when it cannot be read.
std::string read_file(const std::string& path);

}  // namespace hilbench::core
