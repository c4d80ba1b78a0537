// The solution folder written by `fro solve` and read by `fro contrast`, `fro render-retina`, the sim
// and the daemon: DIR/layer_<j>.png (8-bit, display-encoded gamma 2.2), DIR/layer_<j>_linear.png
// (16-bit linear) and DIR/solution.json (the rig, eye, retina, gazes, focal depths, settings).
#pragma once

#include <string>
#include <vector>

#include <nlohmann/json.hpp>
#include <opencv2/core.hpp>

#include "core/status.h"
#include "solver/problem.h"
#include "solver/solve.h"

namespace fro::solver {

// Writes the layer PNGs (each atomically) into `dir`, creating it.
Status write_layers(const std::string& dir, const std::vector<cv::Mat>& layers);
// Reads DIR/layer_<j>_linear.png for j = 0..count-1 (count < 0: as many as exist, at least one).
Result<std::vector<cv::Mat>> read_layers(const std::string& dir, int count = -1);

// solution.json: {"class":"SOLUTION","problem":to_json(spec),"settings":{...},"summary":{...}}.
nlohmann::json solution_json(const ProblemSpec& spec, const SolveOptions& options, const SolveSummary& summary);
Status write_solution_json(const std::string& dir, const nlohmann::json& solution);
// The problem a solution folder was solved for.
Result<ProblemSpec> read_solution_problem(const std::string& dir);

nlohmann::json to_json(const SolveSummary& summary);
// What a solve asked to skip unchanged or empty tiles did (block_update, block_from, block_rows,
// block_cols, block_refused), added to `j`; nothing for a solve that was not asked.
void add_block_fields(const SolveSummary& summary, nlohmann::json& j);

}  // namespace fro::solver
