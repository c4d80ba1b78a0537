#include "core/atomic_file.h"

#include <gtest/gtest.h>

#include <filesystem>

namespace fro {
namespace {

TEST(AtomicFile, ReplacesTheWholeFileAndLeavesNoTemporaries) {
  namespace fs = std::filesystem;
  fs::path dir = fs::temp_directory_path() / ("fro_atomic_" + std::to_string(::getpid()));
  fs::create_directories(dir);
  const std::string path = (dir / "calibration.json").string();
  ASSERT_TRUE(write_file_atomic(path, "old").ok());
  ASSERT_TRUE(write_file_atomic(path, "new contents").ok());
  EXPECT_EQ(*read_file(path), "new contents");
  int entries = 0;
  for (auto& e : fs::directory_iterator(dir)) entries += e.is_regular_file();
  EXPECT_EQ(entries, 1);
  fs::remove_all(dir);
}

TEST(AtomicFile, FailsCleanlyIntoAMissingFolder) {
  Status s = write_file_atomic("/nonexistent-fro-folder/x.json", "data");
  EXPECT_EQ(s.code(), ErrorCode::kIo);
  EXPECT_NE(s.message().find("/nonexistent-fro-folder/x.json"), std::string::npos);
}

TEST(ReadFile, RefusesMissingAndOversizedFiles) {
  EXPECT_EQ(read_file("/nonexistent-fro-file").status().code(), ErrorCode::kNotFound);
  EXPECT_EQ(read_file("/proc/self/exe", 16).status().code(), ErrorCode::kResourceExhausted);
}

}  // namespace
}  // namespace fro
