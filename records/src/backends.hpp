#pragma once
// The two backends behind records::connect.
#include "hilbench/records/database.hpp"

namespace hilbench::records {

std::unique_ptr<Connection> open_sqlite(const std::string& path);
std::unique_ptr<Connection> open_postgres(const std::string& uri);

}  // namespace hilbench::records
