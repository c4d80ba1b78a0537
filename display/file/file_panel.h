// The file backend: each commit writes the panel's frame as the next PNG of a sequence, for
// offline use. URI: file:DIR or file:DIR@WxH (default 700x350); frames are DIR/frame_000000.png,
// frame_000001.png, ..., written atomically. Numbering continues after the frames DIR already
// holds, so nothing is overwritten.
#pragma once

#include <memory>
#include <string>

#include <opencv2/core.hpp>

#include "core/status.h"
#include "display/panel.h"

namespace fro::display::file {

struct FilePanelSpec {
  std::string directory;
  cv::Size size{700, 350};
};

Result<FilePanelSpec> parse_file_uri(const std::string& rest);
// Creates the folder if needed.
Result<std::unique_ptr<Panel>> open_file_panel(const FilePanelSpec& spec);
// "DIR/frame_000012.png".
std::string frame_path(const std::string& directory, uint64_t index);

}  // namespace fro::display::file
