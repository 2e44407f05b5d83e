// The `loopvla preprocess` flow: image files -> (optional client-side resize) -> the model's
// image processor (runtime/preprocess) -> pixel_values + image_grid_thw in a safetensors file.
#pragma once

#include <map>
#include <optional>
#include <string>
#include <vector>

#include "pipeline/client_resize.h"
#include "runtime/host_tensor.h"
#include "runtime/preprocess/image_preprocess.h"

namespace loopvla {

// Reads MODEL_DIR/preprocessor_config.json. Fields absent take transformers' defaults
// (PreprocessorConfig); min_pixels / max_pixels override size.shortest_edge / size.longest_edge
// as in Qwen2VLImageProcessorFast. Throws InputError naming the file and field for a missing
// file, malformed JSON, a wrongly typed or unusable value, or a resample other than bicubic (3).
PreprocessorConfig read_preprocessor_config(const std::string& model_dir);
PreprocessorConfig parse_preprocessor_config(const std::string& json_text, const std::string& name);

struct ClientResize {
  int64_t width = 0;
  int64_t height = 0;
  ClientInterpolation interpolation = ClientInterpolation::kArea;
};

struct PreprocessRequest {
  std::string model_dir;
  std::vector<std::string> images;
  std::optional<ClientResize> client_resize;
};

// {"pixel_values": F32 [rows, C*T*P*P], "image_grid_thw": I64 [images, 3]}.
std::map<std::string, HostTensor> preprocess_tensors(const PreprocessorConfig& config, const std::vector<RgbImage>& images);

// The request's images read, client-resized when asked, and preprocessed (preprocess_tensors).
std::map<std::string, HostTensor> preprocess_request_tensors(const PreprocessRequest& request);

// Reads everything first, then writes `output` atomically: an error leaves no file.
void run_preprocess(const PreprocessRequest& request, const std::string& output);

}  // namespace loopvla
