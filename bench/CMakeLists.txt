find_package(OpenSSL REQUIRED)
add_library(hilbench_bench STATIC src/profile.cpp src/simconfig.cpp src/simworld.cpp src/run.cpp src/analyze.cpp src/verdict.cpp src/validate.cpp src/report_page.cpp src/hash.cpp src/records.cpp src/runfiles.cpp src/station.cpp)
target_include_directories(hilbench_bench PUBLIC include)
target_link_libraries(hilbench_bench PUBLIC hilbench_core hilbench_analysis hilbench_turntable hilbench_sensors
  nlohmann_json::nlohmann_json PRIVATE yaml-cpp OpenSSL::Crypto SQLite::SQLite3)

# Plots: Debian's VTK exports an MPI C target, so MPI (C) comes first (docs/vtk.md).
find_package(MPI COMPONENTS C REQUIRED)
find_package(VTK 9 REQUIRED COMPONENTS CommonCore FiltersSources CommonDataModel RenderingCore RenderingOpenGL2 RenderingFreeType RenderingAnnotation
             IOImage ChartsCore ViewsContext2D RenderingContext2D RenderingContextOpenGL2 InteractionStyle)
add_library(hilbench_report STATIC src/report.cpp)
target_link_libraries(hilbench_report PUBLIC hilbench_bench PRIVATE ${VTK_LIBRARIES})
vtk_module_autoinit(TARGETS hilbench_report MODULES ${VTK_LIBRARIES})

add_executable(hilbench cli/main.cpp cli/common.cpp cli/run.cpp cli/history.cpp cli/calibrate.cpp
  cli/filter.cpp cli/field.cpp cli/sim.cpp cli/turntable.cpp cli/analyze.cpp cli/decode.cpp cli/validate.cpp)
target_link_libraries(hilbench PRIVATE hilbench_bench hilbench_report CLI11::CLI11)
