#include "solver/baseline/bench_scenes.h"

#include <algorithm>
#include <cmath>
#include <random>
#include <string>

namespace fro::solver::baseline {
namespace {

constexpr double kPi = 3.14159265358979323846;

Status check_geometry(const SceneGeometry& g) {
  if (g.width < 8 || g.height < 8) return InvalidArgument("scene geometry: width and height must be >= 8 pixels");
  if (!(g.fov_deg.first > 0 && g.fov_deg.first < 180 && g.fov_deg.second > 0 && g.fov_deg.second < 180))
    return InvalidArgument("scene geometry: fov_deg must lie in (0, 180)");
  return Status::Ok();
}

// Degrees per texture pixel (mean), to place frequencies in cycles per degree.
double deg_per_px(const SceneGeometry& g) { return g.fov_deg.first / g.width; }

cv::Mat disk_alpha(const SceneGeometry& g, double coverage, double cx, double cy) {
  cv::Mat alpha(g.height, g.width, CV_32FC1, cv::Scalar(0));
  const double radius = std::sqrt(coverage * g.width * g.height / kPi);
  const double x0 = cx * g.width, y0 = cy * g.height;
  for (int r = 0; r < g.height; ++r)
    for (int c = 0; c < g.width; ++c) {
      const double d = std::hypot(c + 0.5 - x0, r + 0.5 - y0);
      // One pixel of antialiasing so the edge does not alias differently as the disk moves.
      alpha.at<float>(r, c) = static_cast<float>(std::clamp(radius - d + 0.5, 0.0, 1.0));
    }
  return alpha;
}

}  // namespace

cv::Mat procedural_texture(const SceneGeometry& g, double phase) {
  const int channels = g.grey ? 1 : 3;
  std::mt19937 rng(g.seed);
  std::uniform_real_distribution<double> uni(0.0, 1.0);
  struct Wave {
    double fx, fy, phase, amp[3];
  };
  std::vector<Wave> waves;
  const double cpd[] = {0.5, 1.0, 2.0, 3.0, 4.5, 6.0, 8.0};
  for (double f : cpd) {
    const double angle = uni(rng) * kPi;
    Wave w{f * std::cos(angle), f * std::sin(angle), uni(rng) * 2 * kPi, {}};
    for (double& a : w.amp) a = (0.3 + 0.7 * uni(rng)) / static_cast<double>(std::size(cpd));
    waves.push_back(w);
  }
  struct Blob {
    double x, y, r, value[3];
  };
  std::vector<Blob> blobs;
  for (int i = 0; i < 6; ++i) {
    Blob b{uni(rng) * g.fov_deg.first, uni(rng) * g.fov_deg.second, 0.5 + 1.5 * uni(rng), {}};
    for (double& v : b.value) v = uni(rng);
    blobs.push_back(b);
  }
  cv::Mat out(g.height, g.width, channels == 1 ? CV_32FC1 : CV_32FC3);
  const double px = deg_per_px(g);
  for (int r = 0; r < g.height; ++r) {
    float* line = out.ptr<float>(r);
    for (int c = 0; c < g.width; ++c) {
      const double x = (c + 0.5) * px + phase, y = (r + 0.5) * px;
      for (int ch = 0; ch < channels; ++ch) {
        double v = 0.5;
        for (const Wave& w : waves) v += w.amp[ch] * std::sin(2 * kPi * (w.fx * x + w.fy * y) + w.phase);
        for (const Blob& b : blobs)
          if (std::hypot(x - b.x, y - b.y) < b.r) v = 0.5 * v + 0.5 * b.value[ch];
        line[c * channels + ch] = static_cast<float>(std::clamp(v, 0.05, 0.95));
      }
    }
  }
  return out;
}

Scene single_plane(const SceneGeometry& g, double depth_d) {
  return Scene::single_plane(procedural_texture(g), depth_d, g.fov_deg);
}

Result<Scene> object_on_black(const SceneGeometry& g, double depth_d, double coverage, double cx, double cy) {
  FRO_RETURN_IF_ERROR(check_geometry(g));
  if (!(coverage > 0 && coverage <= 1)) return InvalidArgument("coverage must lie in (0, 1], got " + std::to_string(coverage));
  ScenePlane p;
  p.color = procedural_texture(g);
  p.alpha = disk_alpha(g, coverage, cx, cy);
  p.depth_d = depth_d;
  p.fov_deg = g.fov_deg;
  Scene s;
  s.planes.push_back(std::move(p));
  s.source = "procedural:object_on_black";
  FRO_RETURN_IF_ERROR(validate(s));
  return s;
}

Result<Scene> full_field_rgbd(const SceneGeometry& g, double far_d, double near_d, int slices) {
  FRO_RETURN_IF_ERROR(check_geometry(g));
  if (!(far_d >= 0 && near_d > far_d)) return InvalidArgument("full_field_rgbd: need 0 <= far_d < near_d");
  cv::Mat depth(g.height, g.width, CV_32FC1);
  for (int r = 0; r < g.height; ++r)
    for (int c = 0; c < g.width; ++c) {
      const double t = (r + 0.5) / g.height;  // 0 at the top (far) to 1 at the bottom (near)
      const double bump = std::exp(-(std::pow((c + 0.5) / g.width - 0.55, 2) + std::pow(t - 0.45, 2)) / 0.02);
      depth.at<float>(r, c) = static_cast<float>(far_d + (near_d - far_d) * std::clamp(0.8 * t + 0.6 * bump, 0.0, 1.0));
    }
  return Scene::from_rgbd(procedural_texture(g), depth, g.fov_deg, slices);
}

Result<std::vector<Scene>> small_change_sequence(const SceneGeometry& g, double depth_d, double region_fraction, int frames) {
  FRO_RETURN_IF_ERROR(check_geometry(g));
  if (!(region_fraction > 0 && region_fraction <= 1)) return InvalidArgument("region_fraction must lie in (0, 1]");
  if (frames < 1) return InvalidArgument("frames must be >= 1");
  const cv::Mat base = procedural_texture(g);
  const int side_w = std::max(1, static_cast<int>(std::lround(std::sqrt(region_fraction) * g.width)));
  const int side_h = std::max(1, static_cast<int>(std::lround(std::sqrt(region_fraction) * g.height)));
  const cv::Rect region((g.width - side_w) / 2, (g.height - side_h) / 2, side_w, side_h);
  std::vector<Scene> out;
  for (int f = 0; f < frames; ++f) {
    cv::Mat img = base.clone();
    SceneGeometry gf = g;
    gf.seed = g.seed + 1000u + static_cast<unsigned>(f);
    procedural_texture(gf)(region).copyTo(img(region));
    Scene s = Scene::single_plane(img, depth_d, g.fov_deg);
    s.source = "procedural:small_change#" + std::to_string(f);
    out.push_back(std::move(s));
  }
  return out;
}

Result<std::vector<Scene>> moving_object_sequence(const SceneGeometry& g, double near_d, double far_d, double coverage,
                                                  double step_deg, int frames) {
  FRO_RETURN_IF_ERROR(check_geometry(g));
  if (frames < 1) return InvalidArgument("frames must be >= 1");
  if (!(coverage > 0 && coverage < 1)) return InvalidArgument("coverage must lie in (0, 1)");
  ScenePlane background;
  background.color = procedural_texture(g);
  background.depth_d = far_d;
  background.fov_deg = g.fov_deg;
  SceneGeometry og = g;
  og.seed = g.seed + 7u;
  const cv::Mat object_texture = procedural_texture(og);
  std::vector<Scene> out;
  for (int f = 0; f < frames; ++f) {
    // Left to right and back, so that long sequences stay inside the field.
    const double travel = f * step_deg / g.fov_deg.first;
    const double cycle = std::fmod(travel, 1.2);
    const double cx = 0.2 + (cycle < 0.6 ? cycle : 1.2 - cycle);
    ScenePlane object;
    object.color = object_texture;
    object.alpha = disk_alpha(g, coverage, cx, 0.5);
    object.depth_d = near_d;
    object.fov_deg = g.fov_deg;
    Scene s;
    s.planes = {object, background};
    s.source = "procedural:moving_object#" + std::to_string(f);
    FRO_RETURN_IF_ERROR(validate(s));
    out.push_back(std::move(s));
  }
  return out;
}

}  // namespace fro::solver::baseline
