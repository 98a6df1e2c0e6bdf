#pragma once
// The two backends behind records::connect.
#include "hilbench/records/database.hpp"

namespace hilbench::records {

std::unique_ptr<Connection> open_sqlite(const std::string& path);
std::unique_ptr<Connection> open_postgres(const std::string& uri);

/// How many stop signals came so far (stop_database_waits): a wait that sees it change gives up.
int stop_signals_so_far() noexcept;

}  // namespace hilbench::records
