// Panel URIs, the file backend and the PanelGroup's pacing, with no X server.
#include <filesystem>
#include <thread>

#include <gtest/gtest.h>
#include <opencv2/imgcodecs.hpp>

#include "display/file/file_panel.h"
#include "display/panel.h"
#include "display/panel_group.h"
#include "display/x11/x11_panel.h"

namespace fro::display {
namespace {

PanelRegistry hardware() {
  PanelRegistry r;
  add_hardware_backends(r);
  return r;
}

void expect_refused(const std::string& uri, ErrorCode code, const std::string& says) {
  Result<std::unique_ptr<Panel>> p = hardware().open(uri);
  ASSERT_FALSE(p.ok()) << uri;
  EXPECT_EQ(p.status().code(), code) << uri << ": " << p.status().to_string();
  EXPECT_NE(p.status().message().find(says), std::string::npos) << uri << ": " << p.status().message();
}

TEST(PanelUri, BadUrisAreRefusedClearly) {
  expect_refused("panel0", ErrorCode::kInvalidArgument, "no scheme");
  expect_refused("hdmi:0", ErrorCode::kNotFound, "known: file, x11");
  expect_refused("x11::99", ErrorCode::kInvalidArgument, "X,Y,WxH");
  expect_refused("x11::99@0,0,700", ErrorCode::kInvalidArgument, "'0,0,700'");
  expect_refused("x11::99@0,0,0x350", ErrorCode::kInvalidArgument, "1..16384");
  expect_refused("x11::99@-5,0,700x350", ErrorCode::kInvalidArgument, "whole pixels");
  expect_refused("x11:99@0,0,700x350", ErrorCode::kInvalidArgument, "X display name");
  expect_refused("x11:a b:1@0,0,700x350", ErrorCode::kInvalidArgument, "X display name");
  expect_refused("file:", ErrorCode::kInvalidArgument, "no folder");
  expect_refused("file:/tmp/x@0x3", ErrorCode::kInvalidArgument, "1..16384");
}

TEST(PanelUri, X11FormParses) {
  Result<x11::X11PanelSpec> s = x11::parse_x11_uri(":99@700,0,700x350");
  ASSERT_TRUE(s.ok()) << s.status().to_string();
  EXPECT_EQ(s->display, ":99");
  EXPECT_EQ(s->rect, cv::Rect(700, 0, 700, 350));
  s = x11::parse_x11_uri("@0,10,64x32");
  ASSERT_TRUE(s.ok());
  EXPECT_EQ(s->display, "");
  EXPECT_TRUE(x11::parse_x11_uri("localhost:10.0@0,0,1x1").ok());
}

TEST(PanelUri, AnAbsentXServerIsAnErrorNotACrash) {
  // Qt aborts the process on a display it cannot open; the backend must ask first.
  expect_refused("x11::917@0,0,700x350", ErrorCode::kNotFound, "cannot be opened");
}

class TempDir {
 public:
  TempDir() {
    std::string t = (std::filesystem::temp_directory_path() / "fro-display-test-XXXXXX").string();
    path_ = mkdtemp(t.data());
  }
  ~TempDir() { std::filesystem::remove_all(path_); }
  const std::string& path() const { return path_; }

 private:
  std::string path_;
};

cv::Mat test_frame(cv::Size size, int seed) {
  cv::Mat f(size, CV_8UC3);
  cv::randu(f, seed, 255);
  return f;
}

TEST(FilePanel, WritesAPngSequenceAndNeverOverwrites) {
  TempDir dir;
  const std::string folder = dir.path() + "/layer0";
  {
    Result<std::unique_ptr<Panel>> p = hardware().open("file:" + folder + "@64x32");
    ASSERT_TRUE(p.ok()) << p.status().to_string();
    EXPECT_EQ((*p)->size(), cv::Size(64, 32));
    const cv::Mat a = test_frame({64, 32}, 1), b = test_frame({64, 32}, 2);
    ASSERT_TRUE((*p)->show(a).ok());
    ASSERT_TRUE((*p)->commit().ok());
    ASSERT_TRUE((*p)->show(b).ok());
    ASSERT_TRUE((*p)->commit().ok());
    ASSERT_TRUE((*p)->commit().ok()) << "a commit with nothing new writes nothing";
    EXPECT_EQ(cv::norm(cv::imread(file::frame_path(folder, 0)), a, cv::NORM_INF), 0);
    EXPECT_EQ(cv::norm(cv::imread(file::frame_path(folder, 1)), b, cv::NORM_INF), 0);
    EXPECT_FALSE(std::filesystem::exists(file::frame_path(folder, 2)));
    EXPECT_EQ((*p)->show(test_frame({32, 32}, 3)).code(), ErrorCode::kInvalidArgument);
  }
  // A second run continues the numbering.
  Result<std::unique_ptr<Panel>> again = hardware().open("file:" + folder + "@64x32");
  ASSERT_TRUE(again.ok());
  ASSERT_TRUE((*again)->show(test_frame({64, 32}, 4)).ok());
  ASSERT_TRUE((*again)->commit().ok());
  EXPECT_TRUE(std::filesystem::exists(file::frame_path(folder, 2)));
}

TEST(FilePanel, AFileInTheWayIsRefused) {
  TempDir dir;
  const std::string path = dir.path() + "/plain";
  { std::FILE* f = std::fopen(path.c_str(), "w"); std::fclose(f); }
  EXPECT_FALSE(hardware().open("file:" + path).ok());
}

// A panel that records what it was given, and can be told to fail.
class RecordingPanel final : public Panel {
 public:
  explicit RecordingPanel(bool fail_show = false) : fail_show_(fail_show) {}
  cv::Size size() const override { return {8, 4}; }
  Status show(const cv::Mat& f) override {
    if (fail_show_) return DeviceError("panel unplugged");
    pending = f.clone();
    return Status::Ok();
  }
  Status commit() override {
    if (!pending.empty()) ++commits;
    pending.release();
    return Status::Ok();
  }
  cv::Mat pending;
  int commits = 0;

 private:
  bool fail_show_;
};

TEST(PanelGroup, PresentsAllPanelsAndStampsThem) {
  std::vector<std::unique_ptr<Panel>> panels;
  auto* a = new RecordingPanel();
  auto* b = new RecordingPanel();
  panels.emplace_back(a);
  panels.emplace_back(b);
  PanelGroup group(std::move(panels), {.frame_rate_hz = 1.0});
  const cv::Mat f(4, 8, CV_8UC3, cv::Scalar::all(9));
  const int64_t before = monotonic_ns();
  Result<PresentInfo> i0 = group.present({f, f});
  Result<PresentInfo> i1 = group.present({f, f});
  ASSERT_TRUE(i0.ok() && i1.ok());
  EXPECT_GE(i0->present_ns, before);
  EXPECT_GE(i1->present_ns, i0->present_ns);
  EXPECT_EQ(i0->frame_index, 0u);
  EXPECT_EQ(i1->frame_index, 1u);
  EXPECT_EQ(i1->missed, 0u);
  EXPECT_EQ(a->commits, 2);
  EXPECT_EQ(b->commits, 2);
  EXPECT_EQ(group.present({f}).status().code(), ErrorCode::kInvalidArgument);
}

TEST(PanelGroup, SlotsWithoutANewFrameCountAsMissed) {
  std::vector<std::unique_ptr<Panel>> panels;
  panels.emplace_back(new RecordingPanel());
  PanelGroup group(std::move(panels), {.frame_rate_hz = 100.0});
  const cv::Mat f(4, 8, CV_8UC3);
  ASSERT_TRUE(group.present({f}).ok());
  std::this_thread::sleep_for(std::chrono::milliseconds(55));  // slots 1..4 at least pass empty
  Result<PresentInfo> late = group.present({f});
  ASSERT_TRUE(late.ok());
  EXPECT_GE(late->missed, 4u);
  EXPECT_EQ(group.stats().missed, late->missed);
}

TEST(PanelGroup, WaitForSlotPacesTheStream) {
  std::vector<std::unique_ptr<Panel>> panels;
  panels.emplace_back(new RecordingPanel());
  PanelGroup group(std::move(panels), {.frame_rate_hz = 200.0, .wait_for_slot = true});
  const cv::Mat f(4, 8, CV_8UC3);
  const int64_t t0 = monotonic_ns();
  for (int i = 0; i < 11; ++i) ASSERT_TRUE(group.present({f}).ok());
  EXPECT_GE(monotonic_ns() - t0, 50'000'000 - 1'000'000) << "10 slots of 5 ms after the first frame";
}

TEST(PanelGroup, AFailedShowCommitsNothing) {
  std::vector<std::unique_ptr<Panel>> panels;
  auto* good = new RecordingPanel();
  panels.emplace_back(good);
  panels.emplace_back(new RecordingPanel(true));
  PanelGroup group(std::move(panels), {});
  const cv::Mat f(4, 8, CV_8UC3);
  Result<PresentInfo> r = group.present({f, f});
  ASSERT_FALSE(r.ok());
  EXPECT_NE(r.status().message().find("panel 1"), std::string::npos) << r.status().message();
  EXPECT_EQ(good->commits, 0);
  EXPECT_FALSE(validate(PanelGroupOptions{.frame_rate_hz = -1}).ok());
  EXPECT_FALSE(validate(PanelGroupOptions{.frame_rate_hz = 0, .wait_for_slot = true}).ok());
}

TEST(PanelGroup, OpenNamesThePanelThatFailed) {
  TempDir dir;
  Result<PanelGroup> g = PanelGroup::open(hardware(), {"file:" + dir.path() + "/a", "x11:nonsense"});
  ASSERT_FALSE(g.ok());
  EXPECT_NE(g.status().message().find("panel 1 (x11:nonsense)"), std::string::npos) << g.status().message();
}

}  // namespace
}  // namespace fro::display
