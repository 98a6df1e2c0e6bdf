find_package(OpenSSL REQUIRED)
add_library(hilbench_bench STATIC src/profile.cpp src/simworld.cpp src/run.cpp src/analyze.cpp src/hash.cpp src/records.cpp src/runfiles.cpp)
target_include_directories(hilbench_bench PUBLIC include)
target_link_libraries(hilbench_bench PUBLIC hilbench_core hilbench_analysis hilbench_turntable hilbench_sensors
  nlohmann_json::nlohmann_json PRIVATE yaml-cpp OpenSSL::Crypto SQLite::SQLite3)

add_executable(hilbench src/main.cpp)
target_link_libraries(hilbench PRIVATE hilbench_bench CLI11::CLI11)
