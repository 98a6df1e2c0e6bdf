add_library(hilbench_turntable STATIC src/axis.cpp src/sim.cpp src/client.cpp src/uri.cpp
  src/can.cpp src/canopen.cpp src/cia402_sim.cpp src/can_client.cpp)
target_include_directories(hilbench_turntable PUBLIC $<BUILD_INTERFACE:${CMAKE_CURRENT_SOURCE_DIR}/include> $<INSTALL_INTERFACE:include>)
target_link_libraries(hilbench_turntable PUBLIC hilbench_core PRIVATE PkgConfig::MODBUS)
