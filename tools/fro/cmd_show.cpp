// fro show: puts a solved layer pair, or a calibration test pattern, on the panels through the
// display pipeline (alignment, mirror flips, gamma, dithering), and reports the present.
//   fro show --panel x11::99@0,0,700x350 --panel x11::99@700,0,700x350 --layers out/solve --calibration cal.json --hold-s 10
//   fro show --panel file:/tmp/p0 --panel file:/tmp/p1 --pattern cross --channel r --at 200.5,100.25
#include <algorithm>
#include <chrono>
#include <cstdio>
#include <memory>
#include <sstream>

#include "display/calibration.h"
#include "display/output_pipeline.h"
#include "display/panel_group.h"
#include "display/patterns.h"
#include "display/x11/x11_panel.h"
#include "sim/rig.h"
#include "solver/solution_io.h"
#include "tools/cli/command.h"
#include "tools/cli/parse.h"

namespace fro {
namespace {

using Clock = std::chrono::steady_clock;

double ms_since(Clock::time_point t0) { return std::chrono::duration<double, std::milli>(Clock::now() - t0).count(); }

class ShowCommand final : public cli::Command {
 public:
  std::string name() const override { return "show"; }
  std::string summary() const override { return "Show solved layers or a calibration test pattern on the panels"; }
  void declare(cli::Options& o) override {
    o.option("--panel", &panels_, "Panel URI, once per layer in layer order: x11:[DISPLAY]@X,Y,WxH, file:DIR[@WxH], sim:N");
    o.option("--layers", &layers_dir_, "Solution folder holding layer_<j>_linear.png (fro solve's output)");
    o.option("--pattern", &pattern_, "Test pattern instead of layers: cross, dots or grating");
    o.option("--channel", &channel_, "Light only this colour channel of the pattern: r, g or b (default: white)");
    o.option("--layer", &pattern_layer_, "Show the pattern on this layer only, black on the others (default: all)");
    o.option("--at", &at_, "Pattern centre X,Y in pixels (sub-pixel allowed; default: the panel centre)");
    o.option("--level", &level_, "Linear level of the pattern's lit pixels, 0..1");
    o.option("--period-px", &period_px_, "Grating period in pixels");
    o.option("--angle-deg", &angle_deg_, "Grating angle (0: vertical bars)");
    o.option("--calibration", &calibration_, "Calibration file whose per-colour alignment to apply (default: identity)");
    o.option("--mirror-x", &mirror_x_, "Layers whose panel the beam splitter mirrors left-right, e.g. 1 or 0,1");
    o.option("--transfer", &transfer_, "Panel transfer function: srgb, gamma2.2 or linear");
    o.option("--dither", &dither_, "Dithering before 8-bit quantisation: none, ordered or noise");
    o.option("--frames", &frames_, "Present the frame this many times, paced at --rate-hz (measures the stream)");
    o.option("--rate-hz", &rate_hz_, "Display slot rate for pacing and missed-frame counting");
    o.option("--hold-s", &hold_s_, "Keep the last frame on the panels this long before exiting");
    o.option("--threads", &threads_, "OpenMP threads for align+encode (0: OpenMP's default; 1 on a busy machine)");
    o.option("--sim", &sim_spec_, "The simulated rig behind sim:N panels (sim/rig.h spec, e.g. sim:seed=3)");
  }

  int run(const cli::Context& ctx) override {
    Result<nlohmann::json> out = show();
    if (!out.ok()) return cli::fail(ctx, name(), out.status());
    const auto& j = *out;
    std::ostringstream human;
    human << "showed " << j["source"].get<std::string>() << " on " << panels_.size() << " panels, " << j["frames"].get<uint64_t>()
          << " frames, " << j["missed"].get<uint64_t>() << " missed\n";
    char line[200];
    std::snprintf(line, sizeof line, "align+encode %.2f ms/frame, present %.2f ms mean, %.2f ms max", j["align_encode_ms"].get<double>(),
                  j["present_ms_mean"].get<double>(), j["present_ms_max"].get<double>());
    human << line;
    return cli::emit(ctx, j, human.str());
  }

 private:
  Status validate_options() const {
    if (panels_.empty()) return InvalidArgument("--panel: name at least one panel (once per layer)");
    if (layers_dir_.empty() == pattern_.empty()) return InvalidArgument("give exactly one of --layers DIR and --pattern cross|dots|grating");
    if (!pattern_.empty() && pattern_ != "cross" && pattern_ != "dots" && pattern_ != "grating")
      return InvalidArgument("--pattern: '" + pattern_ + "' is not a pattern (expected cross, dots or grating)");
    if (pattern_.empty() && (!channel_.empty() || !at_.empty() || pattern_layer_ >= 0))
      return InvalidArgument("--channel, --at and --layer apply to --pattern only");
    if (pattern_layer_ >= static_cast<int>(panels_.size()))
      return InvalidArgument("--layer " + std::to_string(pattern_layer_) + ": there are " + std::to_string(panels_.size()) + " panels");
    if (frames_ < 1 || frames_ > 1000000) return InvalidArgument("--frames: must be 1..1000000, got " + std::to_string(frames_));
    if (!(hold_s_ >= 0 && hold_s_ <= 86400)) return InvalidArgument("--hold-s: must be within 0..86400 s");
    if (!(rate_hz_ > 0 && rate_hz_ <= 1000)) return InvalidArgument("--rate-hz: must be in (0, 1000]");
    if (!(level_ >= 0 && level_ <= 1)) return InvalidArgument("--level: must be within 0..1");
    return Status::Ok();
  }

  Result<std::vector<cv::Mat>> pattern_images(const std::vector<cv::Size>& sizes) const {
    std::optional<display::Channel> channel;
    if (!channel_.empty()) {
      FRO_ASSIGN_OR_RETURN(display::Channel c, display::parse_channel(channel_, "--channel"));
      channel = c;
    }
    std::optional<cv::Point2d> at;
    if (!at_.empty()) {
      FRO_ASSIGN_OR_RETURN(std::vector<double> xy, cli::parse_list(at_, "--at"));
      if (xy.size() != 2) return InvalidArgument("--at: expected X,Y, got " + std::to_string(xy.size()) + " numbers");
      at = cv::Point2d(xy[0], xy[1]);
    }
    std::vector<cv::Mat> images;
    for (size_t j = 0; j < sizes.size(); ++j) {
      const cv::Size size = sizes[j];
      if (pattern_layer_ >= 0 && static_cast<int>(j) != pattern_layer_) {
        images.push_back(display::black_image(size));
        continue;
      }
      Result<cv::Mat> img = InternalError("no pattern");
      if (pattern_ == "cross") {
        display::CrossPattern p;
        p.size = size;
        p.centre = at.value_or(cv::Point2d((size.width - 1) / 2.0, (size.height - 1) / 2.0));
        p.colour = {channel, static_cast<float>(level_)};
        img = display::render_cross(p);
      } else if (pattern_ == "dots") {
        display::DotGridPattern p;
        p.size = size;
        p.centre = at;
        p.colour = {channel, static_cast<float>(level_)};
        img = display::render_dot_grid(p);
      } else {
        display::GratingPattern p;
        p.size = size;
        p.period_px = period_px_;
        p.angle_deg = angle_deg_;
        p.mean = p.amplitude = static_cast<float>(level_ / 2);
        p.channel = channel;
        img = display::render_grating(p);
      }
      if (!img.ok()) return img.status().with_context("--pattern " + pattern_);
      images.push_back(std::move(img).value());
    }
    return images;
  }

  Result<nlohmann::json> show() {
    FRO_RETURN_IF_ERROR(validate_options());
    FRO_ASSIGN_OR_RETURN(display::TransferFunction tf, display::parse_transfer_function(transfer_, "--transfer"));
    FRO_ASSIGN_OR_RETURN(display::DitherMode dither, display::parse_dither_mode(dither_, "--dither"));
    std::vector<bool> mirrored(panels_.size(), false);
    if (!mirror_x_.empty()) {
      FRO_ASSIGN_OR_RETURN(std::vector<double> list, cli::parse_list(mirror_x_, "--mirror-x"));
      for (double j : list) {
        if (j != static_cast<int>(j) || j < 0 || j >= static_cast<double>(panels_.size()))
          return InvalidArgument("--mirror-x: " + std::to_string(j) + " is not a layer index below " + std::to_string(panels_.size()));
        mirrored[static_cast<size_t>(j)] = true;
      }
    }
    display::ColorAlignment alignment = display::ColorAlignment::identity(panels_.size());
    if (!calibration_.empty()) {
      FRO_ASSIGN_OR_RETURN(alignment, display::read_alignment(calibration_, panels_.size()));
    }

    // The panels: hardware backends, plus the simulated rig's when a sim: URI is named.
    display::PanelRegistry registry;
    display::add_hardware_backends(registry);
    std::shared_ptr<sim::SimRig> sim_rig;
    const bool wants_sim = std::any_of(panels_.begin(), panels_.end(), [](const std::string& u) { return u.rfind("sim:", 0) == 0; });
    if (wants_sim) {
      FRO_ASSIGN_OR_RETURN(sim::SimOptions so, sim::parse_sim_spec(sim_spec_));
      so.mirror_x = mirrored;
      so.panel_transfer = tf;
      FRO_ASSIGN_OR_RETURN(sim_rig, sim::SimRig::create(so));
      capture::CameraRegistry cameras;
      sim::add_backends(sim_rig, cameras, registry);
    }
    FRO_ASSIGN_OR_RETURN(display::PanelGroup group,
                         display::PanelGroup::open(registry, panels_, {.frame_rate_hz = rate_hz_, .wait_for_slot = frames_ > 1}));

    display::OutputPipelineOptions po;
    for (size_t j = 0; j < panels_.size(); ++j) po.panels.push_back({group.panel(j).size(), mirrored[j], false, alignment.layers[j]});
    po.transfer = tf;
    po.dither = dither;
    po.threads = threads_;
    FRO_ASSIGN_OR_RETURN(display::OutputPipeline pipeline, display::OutputPipeline::create(po));

    std::vector<cv::Size> sizes;
    for (const auto& p : po.panels) sizes.push_back(p.size);
    std::vector<cv::Mat> layers;
    if (!layers_dir_.empty()) {
      FRO_ASSIGN_OR_RETURN(layers, solver::read_layers(layers_dir_, static_cast<int>(panels_.size())));
      for (size_t j = 0; j < layers.size(); ++j)
        if (layers[j].size() != sizes[j])
          return InvalidArgument(layers_dir_ + ": layer " + std::to_string(j) + " is " + std::to_string(layers[j].cols) + "x" +
                                 std::to_string(layers[j].rows) + ", its panel " + panels_[j] + " is " + std::to_string(sizes[j].width) +
                                 "x" + std::to_string(sizes[j].height));
    } else {
      FRO_ASSIGN_OR_RETURN(layers, pattern_images(sizes));
    }

    std::vector<cv::Mat> encoded;
    double align_ms_total = 0;
    display::PresentInfo first{}, last{};
    for (int f = 0; f < frames_; ++f) {
      const auto t0 = Clock::now();
      FRO_RETURN_IF_ERROR(pipeline.process_frame(layers, static_cast<uint64_t>(f), encoded));
      align_ms_total += ms_since(t0);
      FRO_ASSIGN_OR_RETURN(last, group.present(encoded));
      if (f == 0) first = last;
    }
    if (hold_s_ > 0) FRO_RETURN_IF_ERROR(display::x11::pump_events(std::chrono::milliseconds(static_cast<int64_t>(hold_s_ * 1000))));

    const display::PresentStats& st = group.stats();
    nlohmann::json j = {
        {"class", "SHOW"},
        {"panels", panels_},
        {"source", layers_dir_.empty() ? "pattern " + pattern_ : layers_dir_},
        {"alignment", calibration_.empty() ? nlohmann::json("identity") : nlohmann::json(calibration_)},
        {"alignment_applied", display::to_json(alignment)},
        {"mirror_x", mirrored},
        {"transfer", display::transfer_function_name(tf)},
        {"dither", display::dither_mode_name(dither)},
        {"threads", threads_},
        {"frames", st.frames},
        {"missed", st.missed},
        {"rate_hz", rate_hz_},
        {"first_present_ns", first.present_ns},
        {"last_present_ns", last.present_ns},
        {"align_encode_ms", align_ms_total / frames_},
        {"present_ms_mean", st.mean_present_ms},
        {"present_ms_max", st.max_present_ms},
        {"hold_s", hold_s_},
    };
    if (!pattern_.empty()) {
      j["pattern"] = {{"name", pattern_}, {"channel", channel_.empty() ? "white" : channel_}, {"layer", pattern_layer_}, {"level", level_}};
      if (!at_.empty()) j["pattern"]["at"] = at_;
    }
    return j;
  }

  std::vector<std::string> panels_;
  std::string layers_dir_, pattern_, channel_, at_, calibration_, mirror_x_, transfer_ = "srgb", dither_ = "none", sim_spec_ = "sim";
  int pattern_layer_ = -1, frames_ = 1, threads_ = 2;
  double level_ = 1.0, period_px_ = 16.0, angle_deg_ = 0.0, rate_hz_ = 60.0, hold_s_ = 0.0;
};

}  // namespace
FRO_REGISTER_COMMAND("fro", ShowCommand);
}  // namespace fro
