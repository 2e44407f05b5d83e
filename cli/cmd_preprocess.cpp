#include <iostream>
#include <memory>

#include "cli/commands.h"
#include "pipeline/preprocess.h"

namespace loopvla::cli {

Command add_preprocess(CLI::App& app) {
  struct Args {
    std::string model_dir;
    std::vector<std::string> images;
    std::string resize;
    std::string interpolation = "area";
    std::string out;
  };
  auto args = std::make_shared<Args>();
  CLI::App* sub = app.add_subcommand(
      "preprocess", "Image files to pixel_values + image_grid_thw, as the model's Qwen2-VL image processor computes them");
  sub->add_option("MODEL_DIR", args->model_dir, "Checkpoint directory holding preprocessor_config.json")->required();
  sub->add_option("--image", args->images, "PNG or JPEG file (repeat for several images, kept in order)")->required();
  sub->add_option("--resize", args->resize, "Client-side resize to WxH first (OpenCV), e.g. 224x224");
  sub->add_option("--interpolation", args->interpolation, "Client-side resize filter: area | bicubic")->capture_default_str();
  sub->add_option("-o,--output", args->out, "Output .safetensors")->required();
  return [args] {
    PreprocessRequest request{args->model_dir, args->images, std::nullopt};
    if (!args->resize.empty()) {
      ClientResize resize;
      parse_resize_spec(args->resize, resize.width, resize.height);
      resize.interpolation = parse_client_interpolation(args->interpolation);
      request.client_resize = resize;
    }
    run_preprocess(request, args->out);
    std::cout << "wrote " << args->out << " (" << args->images.size() << " image" << (args->images.size() == 1 ? "" : "s")
              << ")\n";
    return 0;
  };
}

}  // namespace loopvla::cli
