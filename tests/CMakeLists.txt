add_executable(unit_tests unit/test_main.cpp)
target_link_libraries(unit_tests PRIVATE hilbench_bench GTest::gtest GTest::gtest_main)
