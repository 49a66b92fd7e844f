// `stationreg gui [PROJECT] [--script FILE]`: the desktop application (only in builds with the UI).
#include <string>
#include <vector>

#include "app/command.h"
#include "ui/app.h"

#ifdef STATIONREG_HAVE_UI
namespace {

int Run(const std::vector<std::string>& a) {
  stationreg::app::Args args(a, {}, {"script", "width", "height"});
  args.ExpectPositional(0, 1, "gui [PROJECT] [--script FILE]");
  stationreg::ui::GuiOptions options;
  if (!args.positional().empty()) options.project = args.positional()[0];
  options.script = args.Get("script");
  options.width = int(args.GetInt("width", options.width));
  options.height = int(args.GetInt("height", options.height));
  return stationreg::ui::RunGui(options);
}

stationreg::app::CommandRegistrar reg({"gui", "gui [PROJECT] [--script FILE] [--width W] [--height H]",
                                       "open the desktop application (with --script: run a command script and exit)",
                                       &Run});

}  // namespace
#endif  // STATIONREG_HAVE_UI
