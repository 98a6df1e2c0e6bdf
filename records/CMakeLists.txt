# Production records: SQLite (Debian's libsqlite3) and PostgreSQL (libpq) behind one schema, the
# outbox, and the statistics over them (docs/records.md).
find_package(PostgreSQL REQUIRED)
find_package(OpenSSL REQUIRED)
add_library(hilbench_records STATIC src/database.cpp src/sqlite.cpp src/postgres.cpp src/store.cpp
  src/outbox.cpp src/stats.cpp)
target_include_directories(hilbench_records PUBLIC $<BUILD_INTERFACE:${CMAKE_CURRENT_SOURCE_DIR}/include> $<INSTALL_INTERFACE:include>)
# libpq's header only: the library is opened when a PostgreSQL URI is first used (postgres.cpp).
target_include_directories(hilbench_records PRIVATE ${PostgreSQL_INCLUDE_DIRS})
target_link_libraries(hilbench_records PUBLIC hilbench_core nlohmann_json::nlohmann_json
  PRIVATE hilbench_version_header SQLite::SQLite3 OpenSSL::Crypto ${CMAKE_DL_LIBS})
