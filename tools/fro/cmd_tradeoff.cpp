// fro tradeoff: the speed/accuracy trade, knob by knob (issue 4, "The trade, measured"). From one
// base problem, each row changes one knob (model, pupil samples, iterations, retinal resolution,
// gazes, focal depths, float/double, solver, weights) and records the time and the quality: worst-gaze
// F_PSNR with the exact model, and the worst contrast-peak error in diopters (a single plane at
// 0.7 D, so the peak belongs there). Writes the table (JSON, Markdown) and a Pareto plot (PNG).
#include <algorithm>
#include <chrono>
#include <cstdio>
#include <sstream>

#include "core/atomic_file.h"
#include "solver/baseline/bench_scenes.h"
#include "solver/baseline/harness.h"
#include "solver/presets.h"
#include "tools/cli/command.h"
#include "tools/plot/plot.h"

namespace fro {
namespace {

namespace bl = solver::baseline;

struct Row {
  std::string knob, value;
  solver::ProblemSpec spec;
  solver::SolveOptions options;
  bool baseline_double = false, baseline_float = false;  // the float/double knob runs the assembled baseline
  // Measured.
  double time_s = 0, cpu_s = 0;
  bl::Quality quality;
  bool on_front = false;
};

class TradeoffCommand final : public cli::Command {
 public:
  std::string name() const override { return "tradeoff"; }
  std::string summary() const override { return "The speed/accuracy trade, knob by knob: table and Pareto plot"; }
  void declare(cli::Options& o) override {
    o.option("--out-dir", &out_dir_, "where tradeoff.json, tradeoff.md and pareto.png go");
    o.option("--knobs", &knobs_, "comma-separated subset of: model,samples,iterations,retina,gazes,focal,precision,solver,weights,presets");
    o.option("--base-iterations", &base_iterations_, "iterations of the base row");
    o.option("--scale", &scale_, "2 (layers 350x175, retina 600x300) or 4 (layers 175x88, retina 300x150): the offline problem divided by this");
  }
  int run(const cli::Context& ctx) override {
    Result<nlohmann::json> out = compute();
    if (!out.ok()) return cli::fail(ctx, name(), out.status());
    return cli::emit(ctx, *out, out->value("markdown", ""));
  }

 private:
  // The base: the offline problem at 1/scale of its resolution (layers 700x350 / scale, retina
  // 1200x600 / scale) so that ~25 rows, each with an exact-model evaluation, fit on two shared cores.
  int layer_w() const { return 700 / scale_; }
  int layer_h() const { return (350 + scale_ - 1) / scale_; }
  int retina_w() const { return 1200 / scale_; }
  int retina_h() const { return 600 / scale_; }
  solver::ProblemSpec base_spec() const {
    solver::ProblemSpec s;
    s.stack = optics::LayerStack::with_depths({1.0, 0.4}, {layer_w(), layer_h(), 38.0, 19.0});
    s.retina = {retina_w(), retina_h(), 38.0, 19.0};
    s.gazes = solver::ProblemSpec::horizontal_gazes(-15, 15, 5);
    s.focal_depths_d = {0.4, 0.55, 0.7, 0.85, 1.0};
    s.pupil_samples = 11;
    s.weights = solver::WeightKind::kStep;
    return s;
  }
  solver::SolveOptions base_options() const {
    solver::SolveOptions o;
    o.model = solver::ModelKind::kExact;
    o.solver = solver::SolverKind::kSart;
    o.iterations = base_iterations_;
    return o;
  }

  bool wanted(const std::string& knob) const {
    if (knobs_.empty()) return true;
    return ("," + knobs_ + ",").find("," + knob + ",") != std::string::npos;
  }

  std::vector<Row> rows() const {
    std::vector<Row> out;
    auto add = [&](const std::string& knob, const std::string& value, auto&& change) {
      if (!wanted(knob)) return;
      Row r;
      r.knob = knob;
      r.value = value;
      r.spec = base_spec();
      r.options = base_options();
      change(r);
      out.push_back(std::move(r));
    };
    const std::string retina = std::to_string(retina_w()) + "x" + std::to_string(retina_h());
    add("base", "exact, SART, " + std::to_string(base_iterations_) + " it, 11x11, " + retina + ", 5x7, step", [](Row&) {});
    add("model", "fast", [](Row& r) { r.options.model = solver::ModelKind::kFast; });
    for (int n : {3, 5, 7}) add("samples", std::to_string(n) + "x" + std::to_string(n), [n](Row& r) { r.spec.pupil_samples = n; });
    for (int it : {5, 10, 100}) add("iterations", std::to_string(it), [it](Row& r) { r.options.iterations = it; });
    for (const auto& [w, h] : {std::pair{retina_w() / 2, retina_h() / 2}, std::pair{retina_w() * 2, retina_h() * 2}})
      add("retina", std::to_string(w) + "x" + std::to_string(h), [w = w, h = h](Row& r) { r.spec.retina = {w, h, 38.0, 19.0}; });
    add("gazes", "1 (RO-like, FRO weights)", [](Row& r) { r.spec.gazes = {{0, 0}}; });
    add("gazes", "3", [](Row& r) { r.spec.gazes = solver::ProblemSpec::horizontal_gazes(-15, 15, 15); });
    add("focal", "1 (0.7 D)", [](Row& r) { r.spec.focal_depths_d = {0.7}; });
    add("focal", "3", [](Row& r) { r.spec.focal_depths_d = {0.4, 0.7, 1.0}; });
    add("precision", "float (assembled baseline)", [](Row& r) { r.baseline_float = true; });
    add("precision", "double (assembled baseline)", [](Row& r) { r.baseline_double = true; });
    add("solver", "fista", [](Row& r) { r.options.solver = solver::SolverKind::kFista; });
    add("solver", "fista, fast model, 10 it", [](Row& r) {
      r.options.solver = solver::SolverKind::kFista;
      r.options.model = solver::ModelKind::kFast;
      r.options.iterations = 10;
    });
    add("weights", "acuity", [](Row& r) { r.spec.weights = solver::WeightKind::kAcuity; });
    for (const char* floor_text : {"0.003", "0.01", "0.03"})
      add("weights", std::string("acuity, rows under ") + floor_text + " dropped", [floor = std::stod(floor_text)](Row& r) {
        r.spec.weights = solver::WeightKind::kAcuity;
        r.spec.weight_params.min_row_weight = floor;
      });
    add("weights", "uniform", [](Row& r) { r.spec.weights = solver::WeightKind::kUniform; });
    for (solver::Preset p : {solver::Preset::kRealtime, solver::Preset::kBalanced, solver::Preset::kReference})
      add("presets", solver::to_string(p) + " (retina / scale)", [p, this](Row& r) {
        solver::apply_preset(p, &r.spec, &r.options);
        r.spec.retina.width /= scale_;  // the table's layers are the panel's / scale
        r.spec.retina.height /= scale_;
      });
    return out;
  }

  Status measure(Row& r, const solver::Scene& scene, const bl::QualityOptions& q) const {
    std::vector<cv::Mat> layers;
    const double cpu0 = bl::process_cpu_seconds();
    if (r.baseline_float || r.baseline_double) {
      FRO_ASSIGN_OR_RETURN(layers, baseline_layers(r, scene));
    } else {
      bl::OfflineCase c{r.spec, r.options, scene, false, false, q};
      FRO_ASSIGN_OR_RETURN(bl::OfflineReport rep, bl::run_offline(c));
      r.time_s = rep.ours.time_s();
      layers = std::move(rep.ours.layers);
    }
    r.cpu_s = bl::process_cpu_seconds() - cpu0;
    FRO_ASSIGN_OR_RETURN(r.quality, bl::measure_quality(layers, scene, base_spec(), q));
    return Status::Ok();
  }

  // The assembled baseline in float or double: assembly + SART, single-threaded, grey scene.
  Result<std::vector<cv::Mat>> baseline_layers(Row& r, const solver::Scene& scene) const {
    solver::ProblemSpec spec = r.spec;
    const bl::BaselineSpec bspec = bl::baseline_spec_for(spec, spec.focal_depths_d);
    FRO_ASSIGN_OR_RETURN(std::vector<cv::Mat> start, solver::linear_blend(scene, spec.stack));
    // Targets for the float matrix's rows (the row set does not depend on the scalar).
    FRO_ASSIGN_OR_RETURN(auto pf, bl::assemble_projection<float>(bspec));
    const std::vector<float> targets = bl::render_baseline_targets(scene, spec, bspec, pf, 1);
    bl::SartOptions so;
    so.iterations = r.options.iterations;
    so.record_residuals = false;
    const auto t0 = std::chrono::steady_clock::now();
    std::vector<cv::Mat> out;
    if (r.baseline_double) {
      FRO_ASSIGN_OR_RETURN(auto pd, bl::assemble_projection<double>(bspec));
      const Eigen::VectorXd b = Eigen::Map<const Eigen::VectorXf>(targets.data(), pf.matrix.rows()).cast<double>();
      FRO_ASSIGN_OR_RETURN(Eigen::VectorXd l, bl::pack_layers<double>(bspec, start, 0));
      FRO_RETURN_IF_ERROR(bl::sart_solve<double>(pd, b, so, &l).status());
      out = bl::unpack_layers(bspec, l);
    } else {
      const Eigen::Map<const Eigen::VectorXf> b(targets.data(), pf.matrix.rows());
      FRO_ASSIGN_OR_RETURN(Eigen::VectorXf l, bl::pack_layers<float>(bspec, start, 0));
      FRO_RETURN_IF_ERROR(bl::sart_solve<float>(pf, b, so, &l).status());
      out = bl::unpack_layers(bspec, l);
    }
    r.time_s = pf.summary.seconds + std::chrono::duration<double>(std::chrono::steady_clock::now() - t0).count();
    return out;
  }

  Result<nlohmann::json> compute() {
    if (base_iterations_ < 1) return InvalidArgument("--base-iterations: must be >= 1");
    if (scale_ != 2 && scale_ != 4) return InvalidArgument("--scale: expected 2 or 4, got " + std::to_string(scale_));
    if (!out_dir_.empty()) FRO_RETURN_IF_ERROR(make_folder(out_dir_, "--out-dir"));  // before the study's minutes
    bl::SceneGeometry g{layer_w(), layer_h(), {38.0, 19.0}, true, 1};  // grey: one channel per row keeps the table affordable
    const solver::Scene scene = bl::single_plane(g, 0.7);
    bl::QualityOptions q;
    q.pupil_samples = 11;
    q.contrast_gazes = {{0, 0}, {15, 0}};
    std::vector<Row> table = rows();
    if (table.empty()) return InvalidArgument("--knobs: no known knob in '" + knobs_ + "'");
    for (Row& r : table) {
      Status st = measure(r, scene, q);
      if (!st.ok()) return st.with_context(r.knob + "=" + r.value);
      std::fprintf(stderr, "tradeoff: %-10s %-34s %8.2f s  %6.2f dB  peak err %.3f D\n", r.knob.c_str(), r.value.c_str(), r.time_s,
                   r.quality.worst_gaze_fpsnr_db, r.quality.worst_contrast_peak_error_d);
    }
    // The Pareto front: no other row is both faster and better.
    for (Row& r : table) {
      r.on_front = std::none_of(table.begin(), table.end(), [&](const Row& o) {
        return &o != &r && o.time_s <= r.time_s && o.quality.worst_gaze_fpsnr_db >= r.quality.worst_gaze_fpsnr_db &&
               (o.time_s < r.time_s || o.quality.worst_gaze_fpsnr_db > r.quality.worst_gaze_fpsnr_db);
      });
    }
    nlohmann::json rows_json = nlohmann::json::array();
    std::ostringstream md;
    md << "| knob | value | time (s) | CPU (s) | worst-gaze F_PSNR (dB) | mean F_PSNR (dB) | contrast-peak error (D) | front |\n"
       << "|---|---|---:|---:|---:|---:|---:|:-:|\n";
    char line[512];
    for (const Row& r : table) {
      rows_json.push_back({{"knob", r.knob}, {"value", r.value}, {"time_s", r.time_s}, {"cpu_s", r.cpu_s},
                           {"worst_gaze_fpsnr_db", r.quality.worst_gaze_fpsnr_db}, {"mean_fpsnr_db", r.quality.mean_fpsnr_db},
                           {"contrast_peak_error_d", r.quality.worst_contrast_peak_error_d}, {"pareto", r.on_front}});
      std::snprintf(line, sizeof line, "| %s | %s | %.2f | %.2f | %.2f | %.2f | %.3f | %s |\n", r.knob.c_str(), r.value.c_str(), r.time_s,
                    r.cpu_s, r.quality.worst_gaze_fpsnr_db, r.quality.mean_fpsnr_db, r.quality.worst_contrast_peak_error_d,
                    r.on_front ? "yes" : "");
      md << line;
    }
    nlohmann::json out{{"class", "TRADEOFF"}, {"rows", rows_json}, {"markdown", md.str()},
                       {"scale", scale_},
                       {"base", "layers " + std::to_string(layer_w()) + "x" + std::to_string(layer_h()) + " at 1.0/0.4 D, retina " +
                                    std::to_string(retina_w()) + "x" + std::to_string(retina_h()) +
                                    ", 5 focal x 7 gazes, 11x11 samples, step, exact, SART"},
                       {"quality", "exact model, 11x11 samples, the base's retina, 5 focal depths and 7 gazes; contrast band 2-4 cpd "
                                   "at gazes 0 and 15 deg; scene: grey plane at 0.7 D"}};
    if (!out_dir_.empty()) {
      FRO_RETURN_IF_ERROR(write_file_atomic(out_dir_ + "/tradeoff.json", out.dump(2) + "\n"));
      FRO_RETURN_IF_ERROR(write_file_atomic(out_dir_ + "/tradeoff.md", md.str()));
      FRO_RETURN_IF_ERROR(write_pareto(table, out_dir_ + "/pareto.png"));
      out["files"] = {out_dir_ + "/tradeoff.json", out_dir_ + "/tradeoff.md", out_dir_ + "/pareto.png"};
    }
    return out;
  }

  static Status write_pareto(const std::vector<Row>& table, const std::string& path) {
    plot::Chart chart;
    chart.title = "Quality against time (one knob changed per point)";
    chart.x_label = "time (s, log)";
    chart.y_label = "worst-gaze F_PSNR (dB)";
    chart.log_x = true;
    std::vector<std::string> knobs;
    for (const Row& r : table)
      if (std::find(knobs.begin(), knobs.end(), r.knob) == knobs.end()) knobs.push_back(r.knob);
    for (const std::string& k : knobs) {
      plot::Series s;
      s.label = k;
      s.markers = true;
      s.line = false;
      for (const Row& r : table)
        if (r.knob == k) s.x.push_back(std::max(r.time_s, 1e-3)), s.y.push_back(r.quality.worst_gaze_fpsnr_db);
      chart.series.push_back(s);
    }
    std::vector<const Row*> front;
    for (const Row& r : table)
      if (r.on_front) front.push_back(&r);
    std::sort(front.begin(), front.end(), [](const Row* a, const Row* b) { return a->time_s < b->time_s; });
    plot::Series f;
    f.label = "Pareto front";
    for (const Row* r : front) f.x.push_back(std::max(r->time_s, 1e-3)), f.y.push_back(r->quality.worst_gaze_fpsnr_db);
    chart.series.push_back(f);
    FRO_ASSIGN_OR_RETURN(cv::Mat img, plot::render_chart(chart));
    return plot::write_png(path, img);
  }

  std::string out_dir_, knobs_;
  int base_iterations_ = 30, scale_ = 4;
};

}  // namespace
FRO_REGISTER_COMMAND("fro", TradeoffCommand);
}  // namespace fro
