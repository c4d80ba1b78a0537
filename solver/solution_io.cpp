#include "solver/solution_io.h"

#include <filesystem>

#include "core/atomic_file.h"
#include "core/json_fields.h"

namespace fro::solver {

namespace {
std::string layer_path(const std::string& dir, int j, bool linear) {
  return (std::filesystem::path(dir) / ("layer_" + std::to_string(j) + (linear ? "_linear.png" : ".png"))).string();
}
}  // namespace

Status write_layers(const std::string& dir, const std::vector<cv::Mat>& layers) {
  FRO_RETURN_IF_ERROR(make_folder(dir, "layer folder"));
  for (size_t j = 0; j < layers.size(); ++j) {
    FRO_RETURN_IF_ERROR(write_png_display(layer_path(dir, static_cast<int>(j), false), layers[j]));
    FRO_RETURN_IF_ERROR(write_png_linear16(layer_path(dir, static_cast<int>(j), true), layers[j]));
  }
  return Status::Ok();
}

Result<std::vector<cv::Mat>> read_layers(const std::string& dir, int count) {
  if (!std::filesystem::is_directory(dir)) return NotFound(dir + ": layers folder does not exist");
  std::vector<cv::Mat> out;
  for (int j = 0; count < 0 || j < count; ++j) {
    const std::string p = layer_path(dir, j, true);
    if (!std::filesystem::exists(p)) {
      if (count < 0 && j > 0) break;
      return NotFound(p + ": layer image missing");
    }
    FRO_ASSIGN_OR_RETURN(LinearImage img, read_png_linear(p, true));
    out.push_back(img.color);
    if (j > 64) return InvalidArgument(dir + ": more than 64 layers");
  }
  return out;
}

nlohmann::json to_json(const SolveSummary& s) {
  nlohmann::json j = {
      {"method", s.method},
      {"model", s.model},
      {"solver", s.solver},
      {"targets", s.targets},
      {"start", s.start},
      {"termination", to_string(s.termination)},
      {"iterations", s.iterations},
      {"channels", s.channels},
      {"residual_history", s.residual_history},
      {"rows", s.rows},
      {"cols", s.cols},
      {"views", s.views},
      {"focal_depths_d", s.focal_depths_d},
      {"setup_s", s.setup_s},
      {"targets_s", s.targets_s},
      {"solve_s", s.solve_s},
      {"time_s", s.time_s},
      {"peak_memory_estimate_mb", static_cast<double>(s.peak_memory_estimate_bytes) / (1 << 20)},
  };
  add_block_fields(s, j);
  return j;
}

void add_block_fields(const SolveSummary& s, nlohmann::json& j) {
  if (!s.block_update && s.block_refused.empty()) return;  // not asked (or nothing to say)
  j["block_update"] = s.block_update;
  if (s.block_update) j["block_from"] = s.block_from;
  j["block_rows"] = s.block_rows;
  j["block_cols"] = s.block_cols;
  if (!s.block_refused.empty()) j["block_refused"] = s.block_refused;
}

nlohmann::json solution_json(const ProblemSpec& spec, const SolveOptions& o, const SolveSummary& summary) {
  nlohmann::json settings = {
      {"method", to_string(o.method)},   {"model", to_string(o.model)},         {"solver", to_string(o.solver)},
      {"targets", to_string(o.targets)}, {"iterations", o.iterations},   {"relaxation", o.relaxation},
      {"prior_weight", o.prior_weight},  {"tolerance", o.tolerance},
      {"start", to_string(o.start)},     {"lfs_views_per_side", o.lfs_views_per_side}, {"eyebox_m", o.eyebox_m},
      {"skip_empty", o.skip_empty},
  };
  return {{"class", "SOLUTION"}, {"problem", to_json(spec)}, {"settings", settings}, {"summary", to_json(summary)}};
}

Status write_solution_json(const std::string& dir, const nlohmann::json& solution) {
  return write_file_atomic((std::filesystem::path(dir) / "solution.json").string(), solution.dump(2) + "\n");
}

Result<ProblemSpec> read_solution_problem(const std::string& dir) {
  const std::string p = (std::filesystem::path(dir) / "solution.json").string();
  if (!std::filesystem::exists(p)) return NotFound(p + ": no solution.json in the layers folder");
  FRO_ASSIGN_OR_RETURN(nlohmann::json j, read_json_file(p, 4u << 20));
  if (!j.is_object() || !j.contains("problem")) return ParseError(p + ": problem: missing (required)");
  return problem_from_json(j["problem"], p + ": problem");
}

}  // namespace fro::solver
