// Scene files: good ones load, bad ones get an error naming the field; targets handle occlusion.
#include <gtest/gtest.h>

#include <filesystem>
#include <fstream>

#include <opencv2/imgcodecs.hpp>

#include "solver/render.h"
#include "solver/scene.h"
#include "solver/solution_io.h"
#include "test_util.h"

namespace fro::solver {
namespace {

namespace fs = std::filesystem;

class SceneFileTest : public ::testing::Test {
 protected:
  void SetUp() override {
    dir_ = fs::temp_directory_path() / ("fro_scene_test_" + std::to_string(::getpid()) + "_" +
                                        ::testing::UnitTest::GetInstance()->current_test_info()->name());
    fs::create_directories(dir_);
    cv::Mat img;
    testing::texture(64, 32, 2).convertTo(img, CV_8U, 255);
    cv::imwrite((dir_ / "a.png").string(), img);
    cv::imwrite((dir_ / "small.png").string(), img(cv::Rect(0, 0, 32, 16)));
  }
  void TearDown() override { fs::remove_all(dir_); }
  std::string write(const std::string& name, const std::string& text) {
    std::ofstream((dir_ / name).string()) << text;
    return (dir_ / name).string();
  }
  fs::path dir_;
};

TEST_F(SceneFileTest, LoadsPlanesWithOptionalFov) {
  auto s = load_scene(write("s.json", R"({"planes":[{"image":"a.png","depth_d":1.0},{"image":"a.png","depth_d":0.5,"fov_deg":[20,10]}]})"));
  ASSERT_TRUE(s.ok()) << s.status().to_string();
  ASSERT_EQ(s->planes.size(), 2u);
  EXPECT_EQ(s->channels(), 1);
  EXPECT_FALSE(s->planes[0].fov_deg.has_value());
  EXPECT_EQ(s->planes[1].fov_deg->first, 20);
  EXPECT_EQ(s->depths_d(), (std::vector<double>{0.5, 1.0}));
}

TEST_F(SceneFileTest, BadFilesNameTheField) {
  struct Case {
    std::string json, code, needle;
  };
  std::ofstream((dir_ / "trunc.png").string(), std::ios::binary) << std::string("\x89PNG\r\n\x1a\n", 8) << "short";
  {
    // A PNG cut in half.
    std::ifstream in((dir_ / "a.png").string(), std::ios::binary);
    std::string bytes((std::istreambuf_iterator<char>(in)), {});
    std::ofstream((dir_ / "half.png").string(), std::ios::binary) << bytes.substr(0, bytes.size() / 2);
  }
  const std::vector<Case> cases = {
      {R"({"planes":[{"image":"missing.png","depth_d":1}]})", "not_found", "planes[0].image"},
      {R"({"planes":[{"image":"trunc.png","depth_d":1}]})", "parse_error", "trunc.png"},
      {R"({"planes":[{"image":"half.png","depth_d":1}]})", "parse_error", "half.png"},
      {R"({"planes":[{"image":"a.png","depth_d":-1}]})", "parse_error", "planes[0].depth_d"},
      {R"({"planes":[{"image":"a.png","depth_d":NaN}]})", "parse_error", "not valid JSON"},
      {R"({"planes":[{"image":"a.png","depth_d":1,"colour":"red"}]})", "parse_error", "colour"},
      {R"({"planes":[{"image":"a.png"}]})", "parse_error", "planes[0].depth_d"},
      {R"({"planes":[]})", "parse_error", "planes"},
      {R"({"plane":[]})", "parse_error", "exactly one"},
      {R"({"planes":[{"image":"a.png","depth_d":1,"fov_deg":[200,10]}]})", "parse_error", "fov_deg"},
      {R"({"rgbd":{"color":"a.png","depth":"small.png","depth_scale_d":0.001}})", "parse_error", "rgbd.depth"},
  };
  for (const auto& c : cases) {
    auto s = load_scene(write("bad.json", c.json));
    ASSERT_FALSE(s.ok()) << c.json;
    EXPECT_EQ(std::string(error_code_name(s.status().code())), c.code) << c.json << " -> " << s.status().to_string();
    EXPECT_NE(s.status().message().find(c.needle), std::string::npos) << c.json << " -> " << s.status().to_string();
  }
  EXPECT_EQ(load_scene((dir_ / "nope.json").string()).status().code(), ErrorCode::kNotFound);
}

TEST_F(SceneFileTest, LoadsAnRgbdPairAsDepthSlices) {
  cv::Mat depth(32, 64, CV_16UC1);
  for (int c = 0; c < 64; ++c) depth.col(c).setTo(c < 32 ? 500 : 1500);  // 0.5 D and 1.5 D at 0.001 D/unit
  cv::imwrite((dir_ / "d.png").string(), depth);
  auto s = load_scene(write("r.json", R"({"rgbd":{"color":"a.png","depth":"d.png","depth_scale_d":0.001,"slices":4}})"));
  ASSERT_TRUE(s.ok()) << s.status().to_string();
  ASSERT_EQ(s->planes.size(), 2u);
  EXPECT_NEAR(s->depths_d().front(), 0.5, 1e-6);
  EXPECT_NEAR(s->depths_d().back(), 1.5, 1e-6);
}

TEST(TargetTest, TheFrontOpaquePlaneOccludesTheBackOne) {
  Scene scene;
  ScenePlane back, front;
  back.color = cv::Mat(32, 64, CV_32FC1, cv::Scalar(0.2));
  back.depth_d = 0.5;
  front.color = cv::Mat(32, 64, CV_32FC1, cv::Scalar(0.9));
  front.alpha = cv::Mat(32, 64, CV_32FC1, cv::Scalar(0));
  front.alpha(cv::Rect(0, 0, 32, 32)).setTo(1);  // the left half is opaque, the right transparent
  front.depth_d = 1.5;
  scene.planes = {back, front};
  const optics::ImageSampling retina{64, 32, 38, 19};
  auto t = render_target(scene, {38, 19}, optics::ViewerModel::paper_eye(), {0, 0}, 1.5, retina, 1);
  ASSERT_TRUE(t.ok()) << t.status().to_string();
  EXPECT_NEAR(t->at<float>(16, 8), 0.9f, 1e-5);
  EXPECT_NEAR(t->at<float>(16, 56), 0.2f, 1e-5);
}

TEST(SolutionIoTest, LayersAndProblemRoundTrip) {
  const fs::path dir = fs::temp_directory_path() / ("fro_solution_io_" + std::to_string(::getpid()));
  std::vector<cv::Mat> layers = {testing::texture(64, 32, 1), testing::texture(64, 32, 2)};
  ASSERT_TRUE(write_layers(dir.string(), layers).ok());
  ProblemSpec spec = testing::small_spec();
  SolveSummary sum;
  ASSERT_TRUE(write_solution_json(dir.string(), solution_json(spec, SolveOptions{}, sum)).ok());
  auto back = read_layers(dir.string(), 2);
  ASSERT_TRUE(back.ok());
  EXPECT_LT(cv::norm((*back)[1], layers[1], cv::NORM_INF), 1.0 / 65535 + 1e-6);  // 16-bit linear
  auto p = read_solution_problem(dir.string());
  ASSERT_TRUE(p.ok()) << p.status().to_string();
  EXPECT_EQ(p->stack.layers[1].depth_d, 0.4);
  EXPECT_EQ(p->retina.width, 64);
  EXPECT_EQ(p->gazes.size(), 3u);
  EXPECT_EQ(p->pupil_samples, 3);
  EXPECT_EQ(read_layers(dir.string(), 3).status().code(), ErrorCode::kNotFound);
  fs::remove_all(dir);
}

}  // namespace
}  // namespace fro::solver
