// core::write_file, the one writer of a run's whole documents: the new version replaces the old
// whole (written beside it and renamed), nothing is left beside it, and a file that cannot be
// written is an error naming it with the system's reason.
#include <gtest/gtest.h>
#include <unistd.h>

#include <filesystem>
#include <string>

#include "hilbench/core/io.hpp"

using namespace hilbench;

TEST(WriteFile, ReplacesTheWholeFileAndLeavesNothingBeside) {
  const std::filesystem::path dir =
      ::testing::TempDir() + "/hilbench_write_" + std::to_string(::getpid());
  std::filesystem::remove_all(dir);
  std::filesystem::create_directories(dir);
  const std::string doc = (dir / "results.json").string();
  core::write_file(doc, std::string(10000, 'a'));
  core::write_file(doc, "{}\n");
  EXPECT_EQ(core::read_file(doc), "{}\n");
  size_t entries = 0;
  for ([[maybe_unused]] const auto& e : std::filesystem::directory_iterator(dir)) ++entries;
  EXPECT_EQ(entries, 1u) << "a temporary file was left beside it";
  try {
    core::write_file((dir / "no-such-folder" / "x.json").string(), "{}");
    ADD_FAILURE() << "a file in a missing folder was written";
  } catch (const std::runtime_error& e) {
    EXPECT_NE(std::string(e.what()).find("x.json: write failed (No such file or directory)"),
              std::string::npos)
        << e.what();
  }
  std::filesystem::remove_all(dir);
}
