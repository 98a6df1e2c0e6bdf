add_subdirectory(app)

find_package(OpenSSL REQUIRED)
add_library(hilbench_bench STATIC src/profile.cpp src/simconfig.cpp src/simworld.cpp src/run.cpp src/analyze.cpp src/verdict.cpp src/measurements.cpp src/names.cpp src/validate.cpp src/report.cpp src/report_page.cpp src/report3d.cpp src/hash.cpp src/records.cpp src/runfiles.cpp src/station_file.cpp src/runlog.cpp src/manifest.cpp src/layout.cpp src/progress.cpp src/doctor.cpp)
target_include_directories(hilbench_bench PUBLIC $<BUILD_INTERFACE:${CMAKE_CURRENT_SOURCE_DIR}/include> $<INSTALL_INTERFACE:include>)
target_link_libraries(hilbench_bench PUBLIC hilbench_core hilbench_app hilbench_analysis hilbench_turntable hilbench_sensors
  hilbench_records nlohmann_json::nlohmann_json ${CMAKE_DL_LIBS} PRIVATE hilbench_version_header yaml-cpp OpenSSL::Crypto spdlog::spdlog)

# Plots: Debian's VTK exports an MPI C target, so MPI (C) comes first (docs/vtk.md).
find_package(MPI COMPONENTS C REQUIRED)
find_package(VTK 9 REQUIRED COMPONENTS CommonCore FiltersSources CommonDataModel RenderingCore RenderingOpenGL2 RenderingFreeType RenderingAnnotation
             IOImage ChartsCore ViewsContext2D RenderingContext2D RenderingContextOpenGL2 InteractionStyle)
# A module loaded on demand (report.cpp dlopens it beside the executable): a command that draws
# nothing loads no VTK library. Its own copy of the static libraries it uses; only its entry point
# is exported.
add_library(hilbench_plots MODULE src/plots.cpp)
find_package(PNG REQUIRED)
target_link_libraries(hilbench_plots PRIVATE hilbench_bench PNG::PNG ${VTK_LIBRARIES})
vtk_module_autoinit(TARGETS hilbench_plots MODULES ${VTK_LIBRARIES})
set_target_properties(hilbench_plots PROPERTIES LIBRARY_OUTPUT_DIRECTORY ${CMAKE_BINARY_DIR}/bin
                      CXX_VISIBILITY_PRESET hidden VISIBILITY_INLINES_HIDDEN ON)
target_link_options(hilbench_plots PRIVATE -Wl,--exclude-libs,ALL)
# Every symbol resolved at link time; not under clang's sanitizers, whose runtime is linked into
# the executable alone (the module finds it there when loaded).
if(NOT (HILBENCH_SANITIZE AND CMAKE_CXX_COMPILER_ID STREQUAL "Clang"))
  target_link_options(hilbench_plots PRIVATE -Wl,--no-undefined)
endif()

add_executable(hilbench cli/main.cpp cli/common.cpp cli/run.cpp cli/records.cpp cli/calibrate.cpp
  cli/filter.cpp cli/field.cpp cli/sim.cpp cli/turntable.cpp cli/analyze.cpp cli/decode.cpp cli/validate.cpp
  cli/station.cpp cli/docs.cpp cli/doctor.cpp)
target_link_libraries(hilbench PRIVATE hilbench_bench hilbench_version_header CLI11::CLI11)
# The station view's declarations only: its code is the module (station/CMakeLists.txt), whole
# in itself; the executable exports nothing to it.
target_include_directories(hilbench PRIVATE ${CMAKE_SOURCE_DIR}/station/include)
add_dependencies(hilbench hilbench_plots hilbench_station_view)
