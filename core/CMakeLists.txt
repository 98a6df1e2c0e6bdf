# The foundation every module stands on: the clock (real or lockstep), serial lines (ports,
# pseudo-terminals, a shared RS-485 line, UART timing), file errors, table lookups.
# It depends on nothing of hilbench; nothing of the application (paths, run files) lives here.
add_library(hilbench_core STATIC src/clock.cpp src/io.cpp src/lookup.cpp src/outcome.cpp src/serial.cpp)
target_include_directories(hilbench_core PUBLIC $<BUILD_INTERFACE:${CMAKE_CURRENT_SOURCE_DIR}/include>
  $<INSTALL_INTERFACE:include>)
target_link_libraries(hilbench_core PUBLIC Threads::Threads)
