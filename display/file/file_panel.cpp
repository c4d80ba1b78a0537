#include "display/file/file_panel.h"

#include <cstdio>
#include <filesystem>
#include <regex>

#include <opencv2/imgcodecs.hpp>

#include "core/atomic_file.h"

namespace fro::display::file {

namespace {

class FilePanel final : public Panel {
 public:
  FilePanel(FilePanelSpec spec, uint64_t next) : spec_(std::move(spec)), next_(next) {}
  cv::Size size() const override { return spec_.size; }

  Status show(const cv::Mat& encoded_bgr8) override {
    if (encoded_bgr8.type() != CV_8UC3 || encoded_bgr8.size() != spec_.size)
      return InvalidArgument("file panel " + spec_.directory + ": expected a CV_8UC3 " + std::to_string(spec_.size.width) + "x" +
                             std::to_string(spec_.size.height) + " frame, got type " + std::to_string(encoded_bgr8.type()) + " " +
                             std::to_string(encoded_bgr8.cols) + "x" + std::to_string(encoded_bgr8.rows));
    encoded_bgr8.copyTo(pending_);
    return Status::Ok();
  }

  Status commit() override {
    if (pending_.empty()) return Status::Ok();  // nothing new since the last commit
    std::vector<uint8_t> png;
    try {
      if (!cv::imencode(".png", pending_, png)) return InternalError("file panel: PNG encoding failed");
    } catch (const cv::Exception& e) {
      return InternalError(std::string("file panel: PNG encoding failed: ") + e.what());
    }
    const std::string path = frame_path(spec_.directory, next_);
    FRO_RETURN_IF_ERROR(write_file_atomic(path, std::string_view(reinterpret_cast<const char*>(png.data()), png.size())));
    ++next_;
    pending_.release();
    return Status::Ok();
  }

 private:
  FilePanelSpec spec_;
  uint64_t next_;
  cv::Mat pending_;
};

}  // namespace

std::string frame_path(const std::string& directory, uint64_t index) {
  char name[64];
  std::snprintf(name, sizeof name, "frame_%06llu.png", static_cast<unsigned long long>(index));
  return (std::filesystem::path(directory) / name).string();
}

Result<FilePanelSpec> parse_file_uri(const std::string& rest) {
  const std::string uri = "file:" + rest;
  FilePanelSpec spec;
  spec.directory = rest;
  static const std::regex kSize(R"(^(.*)@([0-9]{1,5})x([0-9]{1,5})$)");
  std::smatch m;
  if (std::regex_match(rest, m, kSize)) {
    spec.directory = m[1];
    spec.size = {std::stoi(m[2]), std::stoi(m[3])};
    if (spec.size.width < 1 || spec.size.height < 1 || spec.size.width > 16384 || spec.size.height > 16384)
      return InvalidArgument("panel URI '" + uri + "': the panel must be 1..16384 px per side");
  }
  if (spec.directory.empty()) return InvalidArgument("panel URI '" + uri + "': no folder (expected file:DIR or file:DIR@WxH)");
  return spec;
}

Result<std::unique_ptr<Panel>> open_file_panel(const FilePanelSpec& spec) {
  std::error_code ec;
  std::filesystem::create_directories(spec.directory, ec);
  if (ec) return IoError("file panel: cannot create folder '" + spec.directory + "': " + ec.message());
  if (!std::filesystem::is_directory(spec.directory, ec))
    return InvalidArgument("file panel: '" + spec.directory + "' exists and is not a folder");
  // Continue after the highest frame already there.
  uint64_t next = 0;
  static const std::regex kFrame(R"(^frame_([0-9]{6,})\.png$)");
  for (const auto& entry : std::filesystem::directory_iterator(spec.directory, ec)) {
    std::smatch m;
    const std::string name = entry.path().filename().string();
    if (std::regex_match(name, m, kFrame)) next = std::max<uint64_t>(next, std::stoull(m[1]) + 1);
  }
  if (ec) return IoError("file panel: cannot list folder '" + spec.directory + "': " + ec.message());
  return std::unique_ptr<Panel>(new FilePanel(spec, next));
}

}  // namespace fro::display::file
