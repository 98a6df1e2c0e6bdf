# Another project using hilbench's installed libraries (the "dev" component): find_package and
# the namespaced targets, nothing of hilbench's source tree (tests/install/test_dev.sh).
cmake_minimum_required(VERSION 3.25)
project(hilbench_consumer CXX)
set(CMAKE_CXX_STANDARD 20)
find_package(hilbench 0.1 REQUIRED)
add_executable(consumer main.cpp)
target_link_libraries(consumer PRIVATE hilbench::analysis)
