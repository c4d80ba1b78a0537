// Scene files: good ones load, bad ones get an error naming the field; targets handle occlusion.
#include <gtest/gtest.h>

#include <filesystem>
#include <fstream>
#include <limits>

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

// Bad pixel values anywhere in a plane (a vector lane or the row's tail, colour or alpha) are
// refused with what is wrong; good ones at the range's ends pass.
TEST(SceneValidateTest, NamesNonFiniteAndOutOfRangeValuesWhereverTheyLie) {
  const float nan = std::numeric_limits<float>::quiet_NaN(), inf = std::numeric_limits<float>::infinity();
  struct Case {
    bool in_alpha;
    int channels, row, col;  // 61 columns: col 60 lies in the tail past the last group of eight
    float value;
    const char* expected;  // empty: valid
  };
  const Case cases[] = {
      {false, 1, 3, 5, nan, "NaN or infinite"},  {false, 3, 7, 60, nan, "NaN or infinite"},
      {false, 1, 0, 60, inf, "NaN or infinite"}, {false, 3, 31, 0, -inf, "NaN or infinite"},
      {false, 1, 9, 9, 1.5f, "must lie in [0, 1]"}, {false, 3, 2, 60, -0.25f, "must lie in [0, 1]"},
      {true, 1, 4, 60, nan, "alpha holds NaN"},  {true, 3, 4, 4, 1.01f, "alpha must lie in [0, 1]"},
      {false, 3, 5, 60, 1.f, ""},                {true, 1, 5, 6, 0.f, ""},
  };
  for (const Case& c : cases) {
    ScenePlane p;
    p.color = cv::Mat(32, 61, CV_32FC(c.channels), cv::Scalar::all(0.5));
    p.alpha = cv::Mat(32, 61, CV_32FC1, cv::Scalar(1));
    p.depth_d = 1;
    if (c.in_alpha) p.alpha.at<float>(c.row, c.col) = c.value;
    else p.color.ptr<float>(c.row)[c.col * c.channels + c.channels - 1] = c.value;
    Scene scene;
    scene.planes = {p};
    const Status st = validate(scene);
    const std::string what = std::string(c.in_alpha ? "alpha " : "colour ") + std::to_string(c.value) + " at " + std::to_string(c.row) +
                             "," + std::to_string(c.col);
    if (*c.expected == 0) {
      EXPECT_TRUE(st.ok()) << what << ": " << st.to_string();
    } else {
      EXPECT_EQ(st.code(), ErrorCode::kInvalidArgument) << what;
      EXPECT_NE(st.message().find(c.expected), std::string::npos) << what << ": " << st.to_string();
    }
  }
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
