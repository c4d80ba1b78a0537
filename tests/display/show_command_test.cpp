// fro show end to end through file panels: the frames it writes are what the pipeline predicts.
#include <unistd.h>

#include <cstdio>
#include <cstdlib>
#include <filesystem>

#include <gtest/gtest.h>
#include <nlohmann/json.hpp>
#include <opencv2/imgcodecs.hpp>

#include "display/file/file_panel.h"
#include "display/output_pipeline.h"
#include "display/patterns.h"

namespace fro::display {
namespace {

struct CommandRun {
  int status = -1;
  std::string out;
};

CommandRun run_fro(const std::string& args) {
  const char* bin = std::getenv("FRO_BIN_DIR");
  CommandRun r;
  const std::string cmd = std::string(bin ? bin : FRO_BINARY_DIR "/bin") + "/fro " + args + " 2>/dev/null";
  FILE* p = popen(cmd.c_str(), "r");
  if (!p) return r;
  char buf[4096];
  size_t n;
  while ((n = fread(buf, 1, sizeof buf, p)) > 0) r.out.append(buf, n);
  r.status = pclose(p);
  return r;
}

std::string fro_path() {
  const char* bin = std::getenv("FRO_BIN_DIR");
  return std::string(bin ? bin : FRO_BINARY_DIR "/bin") + "/fro";
}

class ShowCommand : public ::testing::Test {
 protected:
  void SetUp() override {
    if (!std::filesystem::exists(fro_path())) GTEST_SKIP() << fro_path() << " is not built";
    dir_ = (std::filesystem::temp_directory_path() / ("fro-show-" + std::to_string(::getpid()))).string();
    std::filesystem::remove_all(dir_);
  }
  void TearDown() override {
    if (!dir_.empty()) std::filesystem::remove_all(dir_);
  }
  std::string dir_;
};

TEST_F(ShowCommand, CrossPatternReachesTheFilePanelsAsPredicted) {
  const CommandRun r = run_fro("show --panel file:" + dir_ + "/p0@200x100 --panel file:" + dir_ +
                    "/p1@200x100 --pattern cross --channel g --layer 1 --at 60.25,40.5 --mirror-x 1 --json");
  ASSERT_EQ(r.status, 0) << r.out;
  const nlohmann::json j = nlohmann::json::parse(r.out);
  EXPECT_EQ(j["class"], "SHOW");
  EXPECT_EQ(j["frames"], 1);
  const cv::Mat p0 = cv::imread(file::frame_path(dir_ + "/p0", 0), cv::IMREAD_UNCHANGED);
  const cv::Mat p1 = cv::imread(file::frame_path(dir_ + "/p1", 0), cv::IMREAD_UNCHANGED);
  ASSERT_FALSE(p0.empty());
  ASSERT_FALSE(p1.empty());
  EXPECT_EQ(cv::countNonZero(p0.reshape(1)), 0) << "layer 0 shows black";
  // The prediction: the same cross through an identity pipeline with layer 1 mirrored.
  CrossPattern c;
  c.size = {200, 100};
  c.centre = {60.25, 40.5};
  c.colour.channel = Channel::kG;
  OutputPipelineOptions o;
  o.panels = {{c.size, false, false, {}}, {c.size, true, false, {}}};
  Result<OutputPipeline> p = OutputPipeline::create(o);
  ASSERT_TRUE(p.ok());
  cv::Mat want;
  ASSERT_TRUE(p->process(1, *render_cross(c), 0, want).ok());
  EXPECT_EQ(cv::norm(p1, want, cv::NORM_INF), 0.0);
  // Mirrored: the cross's green column sits at 199 - 60 on the panel.
  EXPECT_GT(p1.at<cv::Vec3b>(30, 139)[1], 0);
  EXPECT_EQ(p1.at<cv::Vec3b>(30, 60)[1], 0);
}

TEST_F(ShowCommand, BadRequestsFailWithNothingOnStdout) {
  const std::vector<std::string> requests = {"show --pattern cross", "show --panel file:" + dir_ + "/a --pattern spiral",
                                 "show --panel file:" + dir_ + "/a --pattern cross --layers x",
                                 "show --panel hdmi:0 --pattern cross", "show --panel file:" + dir_ + "/a --pattern cross --channel q",
                                 "show --panel file:" + dir_ + "/a --pattern cross --calibration /nonexistent.json"};
  for (const std::string& args : requests) {
    const CommandRun r = run_fro(args + " --json");
    EXPECT_NE(r.status, 0) << args;
    EXPECT_TRUE(r.out.empty()) << args << ": " << r.out;
  }
}

}  // namespace
}  // namespace fro::display
