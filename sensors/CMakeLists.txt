add_library(hilbench_sensors STATIC src/hmr2300r.cpp src/nmea.cpp src/ubx.cpp src/bn250.cpp src/bn250_sim.cpp src/capture.cpp src/devices.cpp)
target_include_directories(hilbench_sensors PUBLIC $<BUILD_INTERFACE:${CMAKE_CURRENT_SOURCE_DIR}/include> $<INSTALL_INTERFACE:include>)
target_link_libraries(hilbench_sensors PUBLIC hilbench_core PRIVATE GeographicLib::GeographicLib)
