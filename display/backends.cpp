#include "display/file/file_panel.h"
#include "display/panel.h"
#include "display/x11/x11_panel.h"

namespace fro::display {

void add_hardware_backends(PanelRegistry& registry) {
  registry.add("x11", [](const std::string& rest) -> Result<std::unique_ptr<Panel>> {
    FRO_ASSIGN_OR_RETURN(x11::X11PanelSpec spec, x11::parse_x11_uri(rest));
    return x11::open_x11_panel(spec);
  });
  registry.add("file", [](const std::string& rest) -> Result<std::unique_ptr<Panel>> {
    FRO_ASSIGN_OR_RETURN(file::FilePanelSpec spec, file::parse_file_uri(rest));
    return file::open_file_panel(spec);
  });
}

}  // namespace fro::display
