#include <cstdio>
#include <iostream>
#include <memory>

#include "cli/commands.h"
#include "pipeline/client_resize.h"
#include "pipeline/inspect.h"
#include "runtime/error.h"

namespace loopvla::cli {

Command add_inspect(CLI::App& app) {
  struct Args {
    std::string path;
    bool json = false;
    bool check_values = false;
    int64_t seq_len = 256;
    std::string image_size = "256x256";
  };
  auto args = std::make_shared<Args>();
  CLI::App* sub = app.add_subcommand("inspect", "Show what a checkpoint directory or safetensors file holds");
  sub->add_option("PATH", args->path, "HF checkpoint directory or .safetensors file")->required();
  sub->add_flag("--json", args->json, "Print the report as JSON");
  sub->add_flag("--check-values", args->check_values, "Scan every tensor for NaN and infinity");
  sub->add_option("--seq-len", args->seq_len, "Loop models: control-step length for the FLOP counts")->capture_default_str();
  sub->add_option("--image-size", args->image_size, "Vision towers: the image WxH their FLOPs are counted for")->capture_default_str();
  return [args] {
    int64_t width = 0, height = 0;
    parse_resize_spec(args->image_size, width, height, "--image-size");
    const auto report = inspect_path(args->path, InspectOptions{args->check_values, args->seq_len, width, height});
    std::cout << (args->json ? report.dump(2) + "\n" : render_inspect_text(report));
    return 0;
  };
}

}  // namespace loopvla::cli
