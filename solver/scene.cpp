#include "solver/scene.h"

#include <algorithm>
#include <cmath>
#include <filesystem>
#include <limits>
#include <set>

#include <opencv2/imgcodecs.hpp>
#include <opencv2/imgproc.hpp>

#include "core/atomic_file.h"
#include "core/json_fields.h"

namespace fro::solver {

namespace {

constexpr int kMaxImageSide = 16384;
constexpr double kMaxImagePixels = 64e6;

std::string plane_name(size_t i) { return "planes[" + std::to_string(i) + "]"; }

// 8/16-bit display-encoded or linear -> float linear in [0, 1].
cv::Mat to_linear_float(const cv::Mat& img, bool linear_encoded) {
  cv::Mat f;
  const double scale = img.depth() == CV_16U ? 1.0 / 65535.0 : img.depth() == CV_8U ? 1.0 / 255.0 : 1.0;
  img.convertTo(f, CV_MAKETYPE(CV_32F, img.channels()), scale);
  if (img.depth() == CV_32F || linear_encoded) return f;
  cv::pow(f, kDisplayGamma, f);
  return f;
}

// Splits colour and alpha; 2-channel PNGs are grey + alpha.
LinearImage split_alpha(const cv::Mat& f) {
  LinearImage out;
  std::vector<cv::Mat> ch;
  cv::split(f, ch);
  if (f.channels() == 1 || f.channels() == 3) {
    out.color = f;
  } else if (f.channels() == 2) {
    out.color = ch[0];
    out.alpha = ch[1];
  } else {
    cv::merge(std::vector<cv::Mat>{ch[0], ch[1], ch[2]}, out.color);
    out.alpha = ch[3];
  }
  return out;
}

// Peeks at a PNG's header and walks its chunks, so that a huge declared size, or a chunk that
// claims more bytes than the file holds, is refused before libpng allocates for it.
Status check_png_header(const std::string& bytes, const std::string& path) {
  static const unsigned char kSig[8] = {0x89, 'P', 'N', 'G', '\r', '\n', 0x1a, '\n'};
  if (bytes.size() < 33 || !std::equal(kSig, kSig + 8, reinterpret_cast<const unsigned char*>(bytes.data())))
    return ParseError(path + ": not a PNG file (bad signature or truncated header)");
  auto be32 = [&](size_t o) {
    const auto* p = reinterpret_cast<const unsigned char*>(bytes.data()) + o;
    return (static_cast<std::uint32_t>(p[0]) << 24) | (p[1] << 16) | (p[2] << 8) | p[3];
  };
  const std::uint32_t w = be32(16), h = be32(20);
  if (w == 0 || h == 0) return ParseError(path + ": PNG declares an empty image");
  if (w > kMaxImageSide || h > kMaxImageSide || static_cast<double>(w) * h > kMaxImagePixels)
    return ResourceExhausted(path + ": PNG declares " + std::to_string(w) + "x" + std::to_string(h) +
                             " pixels, over the limit of " + std::to_string(kMaxImageSide) + " per side / 64 Mpx");
  // Every chunk must lie inside the file. libpng allocates a chunk's declared length before it
  // reads the data: a 270-byte file whose text chunk after the image claimed 1.8 GB made it allocate
  // 1.8 GB (found by fuzz_scene). Nothing after IEND is read.
  for (size_t offset = 8;;) {
    if (bytes.size() - offset < 12)
      return ParseError(path + ": PNG ends at byte " + std::to_string(bytes.size()) + " without an IEND chunk (truncated)");
    const std::uint32_t length = be32(offset);
    const std::string type = bytes.substr(offset + 4, 4);
    const bool type_is_letters = std::all_of(type.begin(), type.end(), [](char c) {
      return (c >= 'A' && c <= 'Z') || (c >= 'a' && c <= 'z');
    });
    if (!type_is_letters)
      return ParseError(path + ": PNG chunk at byte " + std::to_string(offset) + " has no valid type (corrupt)");
    if (offset == 8 && (type != "IHDR" || length != 13))
      return ParseError(path + ": PNG's first chunk must be a 13-byte IHDR");
    if (length > bytes.size() - offset - 12)
      return ParseError(path + ": PNG chunk '" + type + "' at byte " + std::to_string(offset) + " declares " +
                        std::to_string(length) + " bytes, past the end of the file at byte " +
                        std::to_string(bytes.size()) + " (truncated or corrupt)");
    if (type == "IEND") return Status::Ok();
    offset += 12 + static_cast<size_t>(length);
  }
}

bool is_grey(const cv::Mat& color) {
  if (color.channels() == 1) return true;
  if (color.type() == CV_32FC3) {
    // Pixel by pixel, stopping at the first whose channels differ: a colour picture's first few
    // (Scene::channels() runs every solve; splitting the planes cost a few ms a realtime frame).
    for (int r = 0; r < color.rows; ++r) {
      const float* p = color.ptr<float>(r);
      for (int c = 0; c < color.cols; ++c, p += 3)
        if (!(p[0] == p[1] && p[0] == p[2])) return false;
    }
    return true;
  }
  std::vector<cv::Mat> ch;
  cv::split(color, ch);
  return cv::norm(ch[0], ch[1], cv::NORM_INF) == 0 && cv::norm(ch[0], ch[2], cv::NORM_INF) == 0;
}

Result<std::pair<double, double>> read_fov(JsonFields& f, const std::string& key) {
  std::vector<double> v = f.numbers(key, {0, 180, true});
  if (!f.ok()) return f.finish();
  if (v.size() != 2) {
    f.fail(key, "must be [x_deg, y_deg], got " + std::to_string(v.size()) + " values");
    return f.finish();
  }
  if (v[0] >= 180 || v[1] >= 180) {
    f.fail(key, "each field of view must be < 180 deg");
    return f.finish();
  }
  return std::make_pair(v[0], v[1]);
}

}  // namespace

int Scene::channels() const {
  for (const auto& p : planes)
    if (!is_grey(p.color)) return 3;
  return 1;
}

std::vector<double> Scene::depths_d() const {
  std::set<double> s;
  for (const auto& p : planes) s.insert(p.depth_d);
  return {s.begin(), s.end()};
}

Scene Scene::single_plane(cv::Mat img, double depth_d, std::optional<std::pair<double, double>> fov_deg) {
  Scene scene;
  ScenePlane plane;
  if (!img.empty()) {  // an empty picture stays empty, for validate() to refuse by name
    LinearImage li = split_alpha(to_linear_float(img, false));
    plane.color = li.color;
    plane.alpha = li.alpha;
  }
  plane.depth_d = depth_d;
  plane.fov_deg = fov_deg;
  scene.planes.push_back(std::move(plane));
  return scene;
}

Result<Scene> Scene::from_rgbd(cv::Mat color, const cv::Mat& depth_d, std::optional<std::pair<double, double>> fov_deg,
                               int slices) {
  if (color.empty()) return InvalidArgument("rgbd: colour image is empty");
  if (depth_d.type() != CV_32FC1) return InvalidArgument("rgbd: depth must be CV_32FC1 diopters");
  if (depth_d.size() != color.size())
    return InvalidArgument("rgbd: depth is " + std::to_string(depth_d.cols) + "x" + std::to_string(depth_d.rows) +
                           " but colour is " + std::to_string(color.cols) + "x" + std::to_string(color.rows));
  if (slices < 1 || slices > 1024) return InvalidArgument("rgbd: slices must be in [1, 1024], got " + std::to_string(slices));
  double lo = 0, hi = 0;
  for (int r = 0; r < depth_d.rows; ++r)
    for (int c = 0; c < depth_d.cols; ++c) {
      const float d = depth_d.at<float>(r, c);
      if (!std::isfinite(d) || d < 0)
        return InvalidArgument("rgbd: depth at (" + std::to_string(c) + ", " + std::to_string(r) +
                               ") must be finite and >= 0 diopters, got " + std::to_string(d));
    }
  cv::minMaxLoc(depth_d, &lo, &hi);
  LinearImage li = split_alpha(to_linear_float(color, false));
  Scene scene;
  // Each slice is a plane at its bin's mean depth holding the pixels of that bin (alpha 1 there):
  // marching a ray through the slices front to back is marching it through the depth map.
  const int n = hi > lo ? slices : 1;
  for (int b = 0; b < n; ++b) {
    cv::Mat mask(depth_d.size(), CV_32FC1, cv::Scalar(0));
    double sum = 0;
    int count = 0;
    for (int r = 0; r < depth_d.rows; ++r)
      for (int c = 0; c < depth_d.cols; ++c) {
        const double d = depth_d.at<float>(r, c);
        int bin = n == 1 ? 0 : std::min(n - 1, static_cast<int>((d - lo) / (hi - lo) * n));
        if (bin == b) {
          mask.at<float>(r, c) = li.alpha.empty() ? 1.f : li.alpha.at<float>(r, c);
          sum += d;
          ++count;
        }
      }
    if (count == 0) continue;
    ScenePlane p;
    p.color = li.color;
    p.alpha = mask;
    p.depth_d = sum / count;
    p.fov_deg = fov_deg;
    scene.planes.push_back(std::move(p));
  }
  return scene;
}

namespace detail {
// Why not cv::minMaxLoc + cv::checkRange: a stream validates every frame, and those two passes took
// about 4 % of a realtime frame on two 700 x 350 planes (1.98 against 0.33 ms here).
ValueRange value_range(const cv::Mat& m) {
  // Eight lanes each, so that the loop vectorises; v * 0 is 0 for every finite v and NaN otherwise.
  constexpr int kLanes = 8;
  float lo[kLanes], hi[kLanes], poison[kLanes];
  std::fill(lo, lo + kLanes, std::numeric_limits<float>::infinity());
  std::fill(hi, hi + kLanes, -std::numeric_limits<float>::infinity());
  std::fill(poison, poison + kLanes, 0.f);
  const int n = m.cols * m.channels();
  for (int r = 0; r < m.rows; ++r) {
    const float* p = m.ptr<float>(r);
    int i = 0;
    for (; i + kLanes <= n; i += kLanes)
      for (int k = 0; k < kLanes; ++k) {
        const float v = p[i + k];
        lo[k] = v < lo[k] ? v : lo[k];
        hi[k] = v > hi[k] ? v : hi[k];
        poison[k] += v * 0.f;
      }
    for (; i < n; ++i) {
      const float v = p[i];
      lo[0] = v < lo[0] ? v : lo[0];
      hi[0] = v > hi[0] ? v : hi[0];
      poison[0] += v * 0.f;
    }
  }
  ValueRange out;
  out.lo = *std::min_element(lo, lo + kLanes);
  out.hi = *std::max_element(hi, hi + kLanes);
  for (float p : poison) out.finite = out.finite && p == 0.f;
  return out;
}
}  // namespace detail

Status validate(const Scene& scene) {
  if (scene.planes.empty()) return InvalidArgument("scene: has no planes");
  for (size_t i = 0; i < scene.planes.size(); ++i) {
    const auto& p = scene.planes[i];
    const std::string n = plane_name(i);
    if (p.color.empty()) return InvalidArgument(n + ": image is empty");
    if (p.color.type() != CV_32FC1 && p.color.type() != CV_32FC3)
      return InvalidArgument(n + ": image must be CV_32FC1 or CV_32FC3 linear");
    if (!p.alpha.empty() && (p.alpha.type() != CV_32FC1 || p.alpha.size() != p.color.size()))
      return InvalidArgument(n + ": alpha must be CV_32FC1 of the image's size");
    if (std::isnan(p.depth_d)) return InvalidArgument(n + ".depth_d: is NaN");
    if (!std::isfinite(p.depth_d) || p.depth_d < 0)
      return InvalidArgument(n + ".depth_d: must be finite and >= 0 diopters, got " + std::to_string(p.depth_d));
    if (p.fov_deg && !(p.fov_deg->first > 0 && p.fov_deg->first < 180 && p.fov_deg->second > 0 && p.fov_deg->second < 180))
      return InvalidArgument(n + ".fov_deg: must be in (0, 180) deg");
    const detail::ValueRange colour = detail::value_range(p.color);
    if (!colour.finite) return InvalidArgument(n + ": image holds NaN or infinite values");
    if (colour.lo < 0 || colour.hi > 1)
      return InvalidArgument(n + ": image values must lie in [0, 1], got [" + std::to_string(colour.lo) + ", " + std::to_string(colour.hi) + "]");
    if (!p.alpha.empty()) {
      const detail::ValueRange alpha = detail::value_range(p.alpha);
      if (!alpha.finite) return InvalidArgument(n + ": alpha holds NaN or infinite values");
      if (alpha.lo < 0 || alpha.hi > 1) return InvalidArgument(n + ": alpha must lie in [0, 1]");
    }
  }
  return Status::Ok();
}

Result<LinearImage> read_png_linear(const std::string& path, bool linear_encoded) {
  Result<std::string> bytes = read_file(path, 256u << 20);
  if (!bytes.ok()) {
    if (!std::filesystem::exists(path)) return NotFound(path + ": image file does not exist");
    return bytes.status();
  }
  return decode_png_linear(*bytes, path, linear_encoded);
}

Result<LinearImage> decode_png_linear(const std::string& bytes, const std::string& path, bool linear_encoded) {
  FRO_RETURN_IF_ERROR(check_png_header(bytes, path));
  cv::Mat img;
  try {
    std::vector<uchar> buf(bytes.begin(), bytes.end());
    img = cv::imdecode(buf, cv::IMREAD_UNCHANGED);
  } catch (const cv::Exception& e) {
    return ParseError(path + ": cannot decode PNG: " + e.what());
  }
  if (img.empty()) return ParseError(path + ": cannot decode PNG (truncated or corrupt)");
  if (img.depth() != CV_8U && img.depth() != CV_16U) return ParseError(path + ": PNG must be 8- or 16-bit");
  return split_alpha(to_linear_float(img, linear_encoded));
}

namespace {
Status write_png_bytes(const std::string& path, const cv::Mat& img) {
  std::vector<uchar> bytes;
  try {
    if (!cv::imencode(".png", img, bytes)) return IoError(path + ": cannot encode PNG");
  } catch (const cv::Exception& e) {
    return IoError(path + ": cannot encode PNG: " + e.what());
  }
  return write_file_atomic(path, std::string_view(reinterpret_cast<const char*>(bytes.data()), bytes.size()));
}
Status check_linear(const cv::Mat& linear, const std::string& path) {
  if (linear.empty() || (linear.type() != CV_32FC1 && linear.type() != CV_32FC3))
    return InvalidArgument(path + ": image to write must be CV_32FC1 or CV_32FC3");
  return Status::Ok();
}
}  // namespace

Status write_png_display(const std::string& path, const cv::Mat& linear) {
  FRO_RETURN_IF_ERROR(check_linear(linear, path));
  cv::Mat clamped = cv::max(cv::min(linear, 1.0), 0.0), enc;
  cv::pow(clamped, 1.0 / kDisplayGamma, enc);
  cv::Mat out;
  enc.convertTo(out, CV_MAKETYPE(CV_8U, linear.channels()), 255.0);
  return write_png_bytes(path, out);
}

Status write_png_linear16(const std::string& path, const cv::Mat& linear) {
  FRO_RETURN_IF_ERROR(check_linear(linear, path));
  cv::Mat clamped = cv::max(cv::min(linear, 1.0), 0.0), out;
  clamped.convertTo(out, CV_MAKETYPE(CV_16U, linear.channels()), 65535.0);
  return write_png_bytes(path, out);
}

Result<Scene> parse_scene(const nlohmann::json& json, const std::string& base_dir, const std::string& what) {
  namespace fs = std::filesystem;
  auto resolve = [&](const std::string& p) { return fs::path(p).is_absolute() ? p : (fs::path(base_dir) / p).string(); };
  JsonFields top(json, "");
  Scene scene;
  scene.source = what;
  const bool has_planes = top.has("planes"), has_rgbd = top.has("rgbd");
  if (has_planes == has_rgbd) {
    (void)top.finish();
    return ParseError(what + ": needs exactly one of \"planes\" or \"rgbd\"");
  }
  if (has_planes) {
    const nlohmann::json& arr = top.array("planes");
    FRO_RETURN_IF_ERROR(top.finish().with_context(what));
    if (arr.empty()) return ParseError(what + ": planes: must hold at least one plane");
    if (arr.size() > 256) return ParseError(what + ": planes: more than 256 planes");
    for (size_t i = 0; i < arr.size(); ++i) {
      JsonFields f(arr[i], plane_name(i));
      std::string image = f.string("image");
      ScenePlane p;
      if (f.has("depth_d") && arr[i]["depth_d"].is_number() && std::isnan(arr[i]["depth_d"].get<double>()))
        f.fail("depth_d", "is NaN");
      p.depth_d = f.number("depth_d", {0, 1e6});
      if (f.has("fov_deg")) {
        auto fov = read_fov(f, "fov_deg");
        if (!fov.ok()) return fov.status().with_context(what);
        p.fov_deg = *fov;
      }
      FRO_RETURN_IF_ERROR(f.finish().with_context(what));
      auto img = read_png_linear(resolve(image));
      if (!img.ok()) return img.status().with_context(what + ": " + plane_name(i) + ".image");
      p.color = img->color;
      p.alpha = img->alpha;
      scene.planes.push_back(std::move(p));
    }
  } else {
    const nlohmann::json& obj = top.object("rgbd");
    FRO_RETURN_IF_ERROR(top.finish().with_context(what));
    JsonFields f(obj, "rgbd");
    std::string color_path = f.string("color");
    std::string depth_path = f.string("depth");
    const double scale = f.number("depth_scale_d", {0, 1e3, true});
    const double offset = f.number_or("depth_offset_d", 0.0, {0, 1e3});
    const int slices = f.integer_or("slices", 32, {1, 1024});
    std::optional<std::pair<double, double>> fov;
    if (f.has("fov_deg")) {
      auto r = read_fov(f, "fov_deg");
      if (!r.ok()) return r.status().with_context(what);
      fov = *r;
    }
    FRO_RETURN_IF_ERROR(f.finish().with_context(what));
    auto colour = read_png_linear(resolve(color_path));
    if (!colour.ok()) return colour.status().with_context(what + ": rgbd.color");
    Result<std::string> bytes = read_file(resolve(depth_path), 256u << 20);
    if (!bytes.ok()) return (std::filesystem::exists(resolve(depth_path)) ? bytes.status() : NotFound(resolve(depth_path) + ": image file does not exist")).with_context(what + ": rgbd.depth");
    FRO_RETURN_IF_ERROR(check_png_header(*bytes, resolve(depth_path)).with_context(what + ": rgbd.depth"));
    cv::Mat raw;
    try {
      raw = cv::imdecode(std::vector<uchar>(bytes->begin(), bytes->end()), cv::IMREAD_ANYDEPTH);
    } catch (const cv::Exception& e) {
      return ParseError(what + ": rgbd.depth: cannot decode PNG: " + e.what());
    }
    if (raw.empty()) return ParseError(what + ": rgbd.depth: cannot decode PNG (truncated or corrupt)");
    if (raw.depth() != CV_16U || raw.channels() != 1) return ParseError(what + ": rgbd.depth: must be a 16-bit single-channel PNG");
    if (raw.size() != colour->color.size())
      return ParseError(what + ": rgbd.depth: size " + std::to_string(raw.cols) + "x" + std::to_string(raw.rows) +
                        " does not match the colour image's " + std::to_string(colour->color.cols) + "x" +
                        std::to_string(colour->color.rows));
    cv::Mat depth;
    raw.convertTo(depth, CV_32FC1, scale, offset);
    cv::Mat colour_with_alpha = colour->color;
    Scene sliced;
    {
      // Re-attach alpha (if any) as the fourth channel; from_rgbd splits it again.
      cv::Mat c = colour->color;
      if (!colour->alpha.empty()) {
        std::vector<cv::Mat> ch;
        cv::split(c.channels() == 1 ? cv::Mat(c) : c, ch);
        if (ch.size() == 1) ch = {ch[0], ch[0], ch[0]};
        ch.push_back(colour->alpha);
        cv::merge(ch, c);
      }
      auto r = Scene::from_rgbd(c, depth, fov, slices);
      if (!r.ok()) return r.status().with_context(what);
      sliced = std::move(*r);
    }
    scene.planes = std::move(sliced.planes);
  }
  FRO_RETURN_IF_ERROR(validate(scene).with_context(what));
  return scene;
}

Result<Scene> load_scene(const std::string& json_path) {
  if (!std::filesystem::exists(json_path)) return NotFound(json_path + ": scene file does not exist");
  FRO_ASSIGN_OR_RETURN(nlohmann::json j, read_json_file(json_path, 1u << 20));
  const std::string base = std::filesystem::path(json_path).parent_path().string();
  return parse_scene(j, base.empty() ? "." : base, json_path);
}

}  // namespace fro::solver
