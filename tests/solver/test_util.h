// Small problems for the solver tests: 64x32 layers, 3 gazes, 3 pupil samples per side.
#pragma once

#include <cmath>
#include <random>
#include <vector>

#include <opencv2/core.hpp>

#include "solver/problem.h"
#include "solver/scene.h"

namespace fro::solver::testing {

// A deterministic texture with detail at several scales, linear in [0.05, 0.95].
inline cv::Mat texture(int w, int h, int seed = 1, int channels = 1) {
  cv::Mat img(h, w, CV_MAKETYPE(CV_32F, channels));
  std::mt19937 rng(seed);
  std::uniform_real_distribution<float> u(0.f, 1.f);
  const float p1 = u(rng) * 6, p2 = u(rng) * 6;
  for (int r = 0; r < h; ++r)
    for (int c = 0; c < w; ++c)
      for (int k = 0; k < channels; ++k) {
        const float v = 0.5f + 0.25f * std::sin(0.9f * c + p1 + k) * std::cos(0.7f * r + p2) +
                        0.15f * ((((c / 4) + (r / 4)) % 2) ? 1.f : -1.f) + 0.05f * (u(rng) - 0.5f);
        img.ptr<float>(r)[c * channels + k] = std::clamp(v, 0.05f, 0.95f);
      }
  return img;
}

// n floats uniform in [0, 1), the same for a seed.
inline std::vector<float> random_vector(size_t n, unsigned seed) {
  std::mt19937 rng(seed);
  std::uniform_real_distribution<float> u(0.f, 1.f);
  std::vector<float> v(n);
  for (auto& e : v) e = u(rng);
  return v;
}

inline ProblemSpec small_spec(double d0 = 1.6, double d1 = 0.4) {
  ProblemSpec s;
  s.stack = optics::LayerStack::with_depths({d0, d1}, {64, 32, 38.0, 19.0});
  s.retina = {64, 32, 38.0, 19.0};
  s.gazes = ProblemSpec::horizontal_gazes(-10, 10, 10);
  s.focal_depths_d = {0.4, 1.0, 1.6};
  s.pupil_samples = 3;
  s.weights = WeightKind::kUniform;
  s.memory_budget_bytes = std::uint64_t{1} << 30;
  return s;
}

inline Scene plane_scene(double depth_d = 1.0, int w = 64, int h = 32, int channels = 1) {
  return Scene::single_plane(texture(w, h, 3, channels), depth_d);
}

}  // namespace fro::solver::testing
