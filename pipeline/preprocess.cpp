#include "pipeline/preprocess.h"

#include <filesystem>
#include <fstream>
#include <iterator>

#include <nlohmann/json.hpp>

#include "runtime/preprocess/image_file.h"
#include "runtime/error.h"
#include "runtime/io/tensor_io.h"

namespace loopvla {

namespace {

using nlohmann::json;

int64_t integer_field(const json& object, const char* key, int64_t fallback, const std::string& name) {
  const auto it = object.find(key);
  if (it == object.end() || it->is_null()) return fallback;
  if (!it->is_number_integer()) throw InputError(name + ": " + key + " must be an integer, got " + it->dump());
  return it->get<int64_t>();
}

bool bool_field(const json& object, const char* key, bool fallback, const std::string& name) {
  const auto it = object.find(key);
  if (it == object.end() || it->is_null()) return fallback;
  if (!it->is_boolean()) throw InputError(name + ": " + key + " must be true or false, got " + it->dump());
  return it->get<bool>();
}

// A number, or a list of 3 (one per channel): transformers accepts both for mean and std.
std::array<float, 3> channel_field(const json& object, const char* key, std::array<float, 3> fallback, const std::string& name) {
  const auto it = object.find(key);
  if (it == object.end() || it->is_null()) return fallback;
  if (it->is_number()) {
    const float v = it->get<float>();
    return {v, v, v};
  }
  if (!it->is_array() || it->size() != 3 || !(*it)[0].is_number() || !(*it)[1].is_number() || !(*it)[2].is_number()) {
    throw InputError(name + ": " + key + " must be a number or a list of 3 numbers (R, G, B), got " + it->dump());
  }
  // Python floats become a float32 tensor in transformers: round each to float.
  return {static_cast<float>((*it)[0].get<double>()), static_cast<float>((*it)[1].get<double>()),
          static_cast<float>((*it)[2].get<double>())};
}

void read_size(const json& object, PreprocessorConfig& config, const std::string& name) {
  const auto it = object.find("size");
  if (it == object.end() || it->is_null()) return;
  if (!it->is_object()) throw InputError(name + ": size must be an object, got " + it->dump());
  const bool has_min = object.contains("min_pixels") && !object["min_pixels"].is_null();
  const bool has_max = object.contains("max_pixels") && !object["max_pixels"].is_null();
  if ((!it->contains("shortest_edge") && !has_min) || (!it->contains("longest_edge") && !has_max)) {
    throw InputError(name + ": size must contain 'shortest_edge' and 'longest_edge' (or min_pixels / max_pixels be given)");
  }
  config.min_pixels = integer_field(*it, "shortest_edge", config.min_pixels, name + " size");
  config.max_pixels = integer_field(*it, "longest_edge", config.max_pixels, name + " size");
}

std::string read_text_file(const std::string& path) {
  std::ifstream in(path, std::ios::binary);
  if (!in) throw InputError("cannot open " + path);
  return {std::istreambuf_iterator<char>(in), std::istreambuf_iterator<char>()};
}

}  // namespace

PreprocessorConfig parse_preprocessor_config(const std::string& json_text, const std::string& name) {
  json object;
  try {
    object = json::parse(json_text);
  } catch (const json::parse_error& e) {
    throw InputError(name + ": not valid JSON (" + e.what() + ")");
  }
  if (!object.is_object()) throw InputError(name + ": expected a JSON object");
  PreprocessorConfig config;
  read_size(object, config, name);
  config.min_pixels = integer_field(object, "min_pixels", config.min_pixels, name);
  config.max_pixels = integer_field(object, "max_pixels", config.max_pixels, name);
  config.patch_size = integer_field(object, "patch_size", config.patch_size, name);
  config.merge_size = integer_field(object, "merge_size", config.merge_size, name);
  config.temporal_patch_size = integer_field(object, "temporal_patch_size", config.temporal_patch_size, name);
  config.image_mean = channel_field(object, "image_mean", config.image_mean, name);
  config.image_std = channel_field(object, "image_std", config.image_std, name);
  config.do_resize = bool_field(object, "do_resize", config.do_resize, name);
  config.do_rescale = bool_field(object, "do_rescale", config.do_rescale, name);
  config.do_normalize = bool_field(object, "do_normalize", config.do_normalize, name);
  if (const auto it = object.find("rescale_factor"); it != object.end() && !it->is_null()) {
    if (!it->is_number()) throw InputError(name + ": rescale_factor must be a number, got " + it->dump());
    config.rescale_factor = it->get<double>();
  }
  // Only bicubic (PIL's BICUBIC = 3, the processor's default) is implemented.
  if (integer_field(object, "resample", 3, name) != 3) {
    throw InputError(name + ": resample " + object["resample"].dump() + " is not supported (only 3, bicubic)");
  }
  if (!bool_field(object, "do_convert_rgb", true, name)) {
    throw InputError(name + ": do_convert_rgb false is not supported (images are always read as RGB)");
  }
  try {
    validate_preprocessor_config(config);
  } catch (const InputError& e) {
    throw InputError(name + ": " + e.what());
  }
  return config;
}

PreprocessorConfig read_preprocessor_config(const std::string& model_dir) {
  const std::filesystem::path path = std::filesystem::path(model_dir) / "preprocessor_config.json";
  if (!std::filesystem::is_regular_file(path)) {
    throw InputError(path.string() + " not found: preprocess needs the model's image processor parameters");
  }
  return parse_preprocessor_config(read_text_file(path.string()), path.string());
}

std::map<std::string, HostTensor> preprocess_tensors(const PreprocessorConfig& config, const std::vector<RgbImage>& images) {
  PreprocessedImages result = preprocess_images(config, images);
  const int64_t rows = result.rows();
  std::map<std::string, HostTensor> tensors;
  tensors["pixel_values"] = HostTensor::floats({rows, result.row_size}, std::move(result.pixel_values));
  tensors["image_grid_thw"] = HostTensor::ints({static_cast<int64_t>(images.size()), 3}, std::move(result.grid_thw));
  return tensors;
}

std::map<std::string, HostTensor> preprocess_request_tensors(const PreprocessRequest& request) {
  if (request.images.empty()) throw InputError("preprocess: give at least one --image");
  const PreprocessorConfig config = read_preprocessor_config(request.model_dir);
  std::vector<RgbImage> images;
  images.reserve(request.images.size());
  for (const std::string& path : request.images) {
    RgbImage image = read_image_file(path);
    if (request.client_resize) {
      image = client_resize(image, request.client_resize->width, request.client_resize->height,
                            request.client_resize->interpolation);
    }
    images.push_back(std::move(image));
  }
  return preprocess_tensors(config, images);
}

void run_preprocess(const PreprocessRequest& request, const std::string& output) {
  write_tensor_file(output, preprocess_request_tensors(request));
}

}  // namespace loopvla
