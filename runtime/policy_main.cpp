// The `policy` program of a generated runtime (codegen copies this file into every project; it
// is compiled there, against that model's policy.h). Reads a safetensors file of named inputs,
// runs one control step through the C API and writes the outputs under the names and shapes
// `loopvla run` uses.
//
//   policy --inputs IN.safetensors -o OUT.safetensors [--weights FILE] [--recipe R] [--trace]
//          [--repeat N] [--threads N] [--check-weights]
//   policy --check-weights [--weights FILE]
//   policy --image A.png --image B.png --instruction TEXT -o OUT.safetensors [...]
//   policy --serve PORT [--host 127.0.0.1] [--weights FILE] [--recipe R] [--threads N]
//
// --image/--instruction (models generated with a tokenizer and camera frames): one PNG or JPEG per
// view at the compiled frame size, decoded as `loopvla run --image` does; the prompt built by
// policy_set_instruction; OUT holds what `loopvla run` writes for the same files (input_ids, the
// model's outputs, normalized_actions and, for StarVLA policies, unnormalized_actions).
// --serve: StarVLA's websocket policy server (runtime/policy_serve.h), PORT 0 for a free one.
//
// --weights defaults to $POLICY_WEIGHTS, else weights.bin beside the program or one folder up.
// --threads: the kernels' threads (default 0: the CPUs this process may run on); the outputs do
// not depend on it.
// --check-weights: also verify the weights payload's checksum after open (policy_verify_weights;
// open itself checks the header only); alone, only that. A corrupt file is an error (exit 2).
// position_ids, when the model takes them and the file lacks them, are computed as `loopvla run`
// does (0..S-1, or M-RoPE ids from the image placeholders and image_grid_thw).
// A vision model takes camera frames `frames` (U8 [views, height, width, 3], RGB) preprocessed
// by the runtime, or `pixel_values` (F32) computed elsewhere.
#include <algorithm>
#include <chrono>
#include <cstdio>
#include <cstdlib>
#include <cstring>
#include <exception>
#include <filesystem>
#include <iostream>
#include <map>
#include <memory>
#include <string>
#include <vector>

#include "policy.h"
#include "runtime/error.h"
#include "runtime/host_tensor.h"
#include "runtime/io/tensor_io.h"
#include "runtime/policy_serve.h"
#include "runtime/positions.h"
#include "runtime/thread_pool.h"
#ifdef POLICY_WITH_IMAGE_FILES
#include "runtime/preprocess/image_file.h"
#endif

namespace {

using loopvla::HostTensor;
using loopvla::InputError;

struct Args {
  std::string inputs, output, weights, recipe, instruction, host = "127.0.0.1";
  std::vector<std::string> images;
  int serve_port = -1;  // -1: not serving
  bool trace = false;
  bool check_weights = false;
  int repeat = 1;
  int threads = 0;
};

[[noreturn]] void usage(const std::string& problem) {
  throw InputError(problem +
                   "\nusage: policy (--inputs IN.safetensors | --image FILE... --instruction TEXT) -o OUT.safetensors [--weights FILE] [--recipe R] [--trace] [--repeat N] [--threads N] [--check-weights]"
                   "\n       policy --serve PORT [--host ADDRESS] [--weights FILE] [--recipe R] [--threads N]"
                   "\n       policy --check-weights [--weights FILE]");
}

// A whole decimal number within [low, high], or a usage error naming the flag.
int int_flag(const std::string& flag, const std::string& text, int low, int high) {
  size_t used = 0;
  long value = 0;
  try {
    value = std::stol(text, &used);
  } catch (const std::exception&) {
    used = 0;
  }
  if (used == 0 || used != text.size() || value < low || value > high) {
    usage(flag + " must be a whole number within " + std::to_string(low) + ".." + std::to_string(high) + ", not '" + text + "'");
  }
  return static_cast<int>(value);
}

Args parse(int argc, char** argv) {
  Args a;
  for (int i = 1; i < argc; ++i) {
    const std::string flag = argv[i];
    auto value = [&]() -> std::string {
      if (i + 1 >= argc) usage(flag + " needs a value");
      return argv[++i];
    };
    if (flag == "--inputs") a.inputs = value();
    else if (flag == "-o" || flag == "--output") a.output = value();
    else if (flag == "--weights") a.weights = value();
    else if (flag == "--recipe") a.recipe = value();
    else if (flag == "--image") a.images.push_back(value());
    else if (flag == "--instruction") a.instruction = value();
    else if (flag == "--serve") a.serve_port = int_flag(flag, value(), 0, 65535);
    else if (flag == "--host") a.host = value();
    else if (flag == "--trace") a.trace = true;
    else if (flag == "--check-weights") a.check_weights = true;
    else if (flag == "--repeat") a.repeat = int_flag(flag, value(), 1, 1000000);
    else if (flag == "--threads") a.threads = int_flag(flag, value(), 0, loopvla::ThreadPool::kMaxThreads);
    else usage("unknown flag '" + flag + "'");
  }
  if (a.serve_port >= 0) {
    if (!a.inputs.empty() || !a.images.empty() || !a.instruction.empty() || !a.output.empty()) usage("--serve takes no --inputs, --image, --instruction or -o");
    return a;
  }
  const bool words = !a.instruction.empty() || !a.images.empty();
  if (a.check_weights && !words && a.inputs.empty() && a.output.empty()) return a;  // --check-weights alone
  if (words && !a.inputs.empty()) usage("give --inputs or --image/--instruction, not both");
  if (!words && a.inputs.empty()) usage("--inputs (or --instruction with an --image per view) is required");
  if (words && a.instruction.empty()) usage("--image needs --instruction");
  if (a.output.empty()) usage("-o is required");
  return a;
}

std::string default_weights(const char* argv0) {
  if (const char* env = std::getenv("POLICY_WEIGHTS")) return env;
  std::error_code ec;
  std::filesystem::path exe = std::filesystem::read_symlink("/proc/self/exe", ec);
  if (ec) exe = argv0;
  for (const auto& dir : {exe.parent_path(), exe.parent_path().parent_path()}) {
    if (std::filesystem::exists(dir / "weights.bin")) return (dir / "weights.bin").string();
  }
  throw InputError("no weights.bin beside " + exe.string() + " or one folder up; give --weights");
}

// position_ids as `loopvla run` computes them, when the model takes them and the file lacks them
// (with the tower's own grids when the file has no image_grid_thw).
void complete_positions(std::map<std::string, HostTensor>& inputs) {
#ifdef POLICY_IMAGE_GRIDS
  if (!inputs.count("image_grid_thw")) {
    std::vector<int64_t> grids = POLICY_IMAGE_GRIDS;
    const auto images = static_cast<int64_t>(grids.size() / 3);
    inputs["image_grid_thw"] = HostTensor::ints({images, 3}, std::move(grids));
  }
#endif
  for (int i = 0; i < policy_input_count(); ++i) {
    const policy_tensor spec = policy_input_spec(i);
    if (std::string(spec.name) != "position_ids" || inputs.count("position_ids")) continue;
    HostTensor ids = loopvla::position_ids_for(inputs, spec.rank, POLICY_IMAGE_TOKEN_ID, POLICY_SPATIAL_MERGE);
    inputs["position_ids"] = std::move(ids);  // computed first: it reads `inputs`
  }
}

std::string expected_shape(const policy_tensor& spec) {
  std::string text;
  for (int d = 0; d < spec.rank; ++d) text += (d ? ", " : "") + (spec.shape[d] == -1 ? std::string("S") : std::to_string(spec.shape[d]));
  return "[" + text + "]";
}

// A U8 input (camera frames) as bytes: the file's integers, each within 0..255. The tensor
// reader widens every integer dtype, so U8 files and integer files holding 0..255 both work.
const uint8_t* as_bytes(const policy_tensor& spec, const HostTensor& t, std::vector<uint8_t>& storage) {
  storage.resize(t.i64.size());
  for (size_t i = 0; i < t.i64.size(); ++i) {
    if (t.i64[i] < 0 || t.i64[i] > 255) throw InputError(std::string("input '") + spec.name + "' value " + std::to_string(t.i64[i]) + " at element " + std::to_string(i) + " is outside 0..255");
    storage[i] = static_cast<uint8_t>(t.i64[i]);
  }
  return storage.data();
}

// Points the step's inputs at the file's tensors, checking dtype, rank, dims and one S for all.
// An input with an alternative (frames or pixel_values) may be absent when the other is there.
policy_inputs bind_inputs(const std::map<std::string, HostTensor>& inputs, std::vector<uint8_t>& bytes) {
  policy_inputs in{};
  in.seq_len = 0;
  for (int i = 0; i < policy_input_count(); ++i) {
    const policy_tensor spec = policy_input_spec(i);
    const auto it = inputs.find(spec.name);
    const int other = policy_input_alternative(i);
    if (it == inputs.end() && other >= 0 && inputs.count(policy_input_spec(other).name)) continue;
    if (it == inputs.end()) {
      throw InputError(std::string("input '") + spec.name + "' is required" + (other >= 0 ? std::string(" (or '") + policy_input_spec(other).name + "')" : ""));
    }
    if (other >= 0 && i > other && inputs.count(policy_input_spec(other).name)) {
      throw InputError(std::string("give '") + spec.name + "' or '" + policy_input_spec(other).name + "', not both");
    }
    const HostTensor& t = it->second;
    const bool ints = spec.dtype != POLICY_F32;
    if ((t.dtype == loopvla::DType::kI64) != ints) throw InputError(std::string("input '") + spec.name + "' must be " + (ints ? "integer" : "float"));
    bool sizes = static_cast<int>(t.shape.size()) == spec.rank;
    for (int d = 0; sizes && d < spec.rank; ++d) {
      if (spec.shape[d] == -1) {
        if (in.seq_len == 0) in.seq_len = t.shape[d];
        if (t.shape[d] != in.seq_len) throw InputError(std::string("input '") + spec.name + "' disagrees with another input on the sequence length");
      } else {
        sizes = t.shape[d] == spec.shape[d];
      }
    }
    if (!sizes) throw InputError(std::string("input '") + spec.name + "' has shape " + loopvla::shape_string(t.shape) + ", the runtime takes " + expected_shape(spec));
    const void* data = spec.dtype == POLICY_U8 ? static_cast<const void*>(as_bytes(spec, t, bytes))
                       : ints                   ? static_cast<const void*>(t.i64.data())
                                                : static_cast<const void*>(t.f32.data());
    policy_set_input(&in, i, data);
  }
#ifdef POLICY_VIEWS
  if (inputs.count("frames")) {
    in.frame_height = POLICY_FRAME_HEIGHT;  // the shape was checked against the spec above
    in.frame_width = POLICY_FRAME_WIDTH;
  }
#endif
  return in;
}

std::map<std::string, HostTensor> collect_outputs(const policy_outputs& out) {
  std::map<std::string, HostTensor> tensors;
  for (int i = 0; i < policy_output_count(); ++i) {
    const policy_tensor t = policy_output(&out, i);
    std::vector<int64_t> shape(t.shape, t.shape + t.rank);
    int64_t count = 1;
    for (int64_t d : shape) count *= d;
    if (t.dtype == POLICY_I64) {
      const auto* p = static_cast<const int64_t*>(t.data);
      tensors[t.name] = HostTensor::ints(shape, std::vector<int64_t>(p, p + count));
    } else {
      const auto* p = static_cast<const float*>(t.data);
      tensors[t.name] = HostTensor::floats(shape, std::vector<float>(p, p + count));
    }
  }
  return tensors;
}

// Per iteration: s, p, remaining mass after it, and whether the rule stopped there.
void print_trace(const std::map<std::string, HostTensor>& out) {
  const auto s = out.find("halting_s"), p = out.find("halting_p"), r = out.find("remaining");
  const auto run = out.find("iterations_run"), selected = out.find("selected_iteration");
  if (s == out.end() || p == out.end() || r == out.end() || run == out.end() || selected == out.end()) {
    std::printf("trace: this model has no halting loop\n");
    return;
  }
  const int64_t n = run->second.i64.at(0);
  for (int64_t i = 0; i < n; ++i) {
    double cumulative = 0;
    for (int64_t j = 0; j <= i; ++j) cumulative += p->second.f32[static_cast<size_t>(j)];
    std::printf("iteration %lld: s %.6f  p %.6f  sum p %.6f  remaining %.6f  %s\n", static_cast<long long>(i + 1), static_cast<double>(s->second.f32[static_cast<size_t>(i)]),
                static_cast<double>(p->second.f32[static_cast<size_t>(i)]), cumulative, static_cast<double>(r->second.f32[static_cast<size_t>(i + 1)]),
                i + 1 == n ? (n == POLICY_MAX_ITERATIONS ? "stop (bound)" : "stop") : "continue");
  }
  std::printf("selected iteration %lld of %lld run\n", static_cast<long long>(selected->second.i64.at(0)), static_cast<long long>(n));
}

// --image/--instruction: the frames decoded as `loopvla run --image` decodes them, then the prompt
// of the instruction (policy_set_instruction). `frames` holds the views' pixels.
policy_inputs instruction_inputs(policy_handle* handle, const Args& args, [[maybe_unused]] std::vector<uint8_t>& frames) {
  policy_inputs in{};
#ifdef POLICY_VIEWS
  if (args.images.size() != POLICY_VIEWS) {
    throw InputError("the runtime takes " + std::to_string(POLICY_VIEWS) + " --image (one per view, in the model's order), got " + std::to_string(args.images.size()));
  }
#ifdef POLICY_WITH_IMAGE_FILES
  frames.clear();
  for (const std::string& path : args.images) {
    const loopvla::RgbImage image = loopvla::read_image_file(path);
    if (image.height != POLICY_FRAME_HEIGHT || image.width != POLICY_FRAME_WIDTH) {
      throw InputError(path + " is " + std::to_string(image.width) + "x" + std::to_string(image.height) + "; the runtime was generated for " +
                       std::to_string(POLICY_FRAME_WIDTH) + "x" + std::to_string(POLICY_FRAME_HEIGHT) + " frames (codegen --image-size)");
    }
    frames.insert(frames.end(), image.pixels.begin(), image.pixels.end());
  }
  in.frames = frames.data();
  in.frame_height = POLICY_FRAME_HEIGHT;
  in.frame_width = POLICY_FRAME_WIDTH;
#else
  throw InputError("--image: this policy program was built without libpng/libjpeg (Debian: libpng-dev libjpeg-dev; rebuild the project)");
#endif
#else
  if (!args.images.empty()) throw InputError("--image: this runtime takes no camera frames (a model without a vision tower, or generated without a preprocessor config)");
#endif
  if (policy_set_instruction(handle, &in, args.instruction.c_str()) != 0) throw InputError(policy_last_error(handle));
  return in;
}

// What `loopvla run --instruction` adds to the model's outputs: the prompt as tokenized and, for a
// StarVLA policy, the selected chunk normalized and un-normalized (pipeline/policy_prompt.h).
void add_instruction_outputs([[maybe_unused]] const policy_inputs& in, [[maybe_unused]] std::map<std::string, HostTensor>& tensors) {
#ifdef POLICY_HAS_INSTRUCTION
  tensors["input_ids"] = HostTensor::ints({in.seq_len}, std::vector<int64_t>(in.input_ids, in.input_ids + in.seq_len));
#endif
#ifdef POLICY_HAS_ACTION_STATISTICS
  const HostTensor& action = tensors.at("action");
  HostTensor unnormalized = action;
  if (policy_unnormalize_actions(action.f32.data(), static_cast<int64_t>(action.f32.size()), unnormalized.f32.data()) != 0) {
    throw InputError("action has shape " + loopvla::shape_string(action.shape) + ", not a multiple of the action dimension");
  }
  tensors["normalized_actions"] = action;
  tensors["unnormalized_actions"] = std::move(unnormalized);
#endif
}

int serve(policy_handle* handle, const policy_recipe& recipe, const Args& args, const std::string& weights) {
#ifdef POLICY_WITH_SERVER
  return loopvla::policy_program::serve_policy(handle, recipe, {args.host, static_cast<uint16_t>(args.serve_port), weights});
#else
  (void)handle, (void)recipe, (void)args, (void)weights;
  throw InputError("--serve: this policy program was built without the server (it is built for models that take camera frames and an instruction, "
                   "where Boost and msgpack-cxx are found; Debian: libboost-dev libmsgpack-cxx-dev)");
#endif
}

// policy_verify_weights on an open handle; InputError when the payload is bad.
double verify_weights(policy_handle* handle) {
  char error[512] = "";
  const auto start = std::chrono::steady_clock::now();
  if (policy_verify_weights(handle, error, sizeof error) != 0) throw InputError(error);
  return std::chrono::duration<double, std::milli>(std::chrono::steady_clock::now() - start).count();
}

// --check-weights without inputs: open, verify, report.
int check_weights_only(const Args& args, const char* argv0) {
  const std::string weights = args.weights.empty() ? default_weights(argv0) : args.weights;
  char error[512] = "";
  const auto open_start = std::chrono::steady_clock::now();
  policy_handle* opened = policy_open(weights.c_str(), args.threads, error, sizeof error);
  if (opened == nullptr) throw InputError(error);
  const std::unique_ptr<policy_handle, void (*)(policy_handle*)> handle(opened, policy_close);
  const double open_ms = std::chrono::duration<double, std::milli>(std::chrono::steady_clock::now() - open_start).count();
  const double ms = verify_weights(handle.get());
  std::printf("%s: open %.2f ms, checksum ok (%.2f ms)\n", weights.c_str(), open_ms, ms);
  return 0;
}

int run(int argc, char** argv) {
  const Args args = parse(argc, argv);
  if (args.check_weights && args.inputs.empty() && args.instruction.empty() && args.serve_port < 0) return check_weights_only(args, argv[0]);
  policy_recipe recipe = policy_default_recipe();
  char error[512] = "";
  if (!args.recipe.empty() && policy_parse_recipe(args.recipe.c_str(), &recipe, error, sizeof error) != 0) throw InputError(error);
  std::map<std::string, HostTensor> inputs;
  std::vector<uint8_t> frame_bytes;
  policy_inputs in{};
  if (!args.inputs.empty()) {  // the file is checked before the weights are opened
    inputs = loopvla::read_tensor_file(args.inputs);
    complete_positions(inputs);
    in = bind_inputs(inputs, frame_bytes);
  }
  const std::string weights = args.weights.empty() ? default_weights(argv[0]) : args.weights;
  const auto open_start = std::chrono::steady_clock::now();
  policy_handle* opened = policy_open(weights.c_str(), args.threads, error, sizeof error);
  if (opened == nullptr) throw InputError(error);
  const std::unique_ptr<policy_handle, void (*)(policy_handle*)> handle(opened, policy_close);
  const double open_ms = std::chrono::duration<double, std::milli>(std::chrono::steady_clock::now() - open_start).count();
  const double check_ms = args.check_weights ? verify_weights(handle.get()) : 0.0;
  if (args.serve_port >= 0) return serve(handle.get(), recipe, args, weights);
  if (!args.instruction.empty()) in = instruction_inputs(handle.get(), args, frame_bytes);
  policy_outputs out{};
  std::vector<double> step_ms;
  for (int i = 0; i < args.repeat; ++i) {
    const auto start = std::chrono::steady_clock::now();
    if (policy_step(handle.get(), &in, &recipe, &out) != 0) throw InputError(policy_last_error(handle.get()));
    step_ms.push_back(std::chrono::duration<double, std::milli>(std::chrono::steady_clock::now() - start).count());
  }
  auto tensors = collect_outputs(out);
  if (!args.instruction.empty()) add_instruction_outputs(in, tensors);
  const int threads = policy_threads(handle.get());
  loopvla::write_tensor_file(args.output, tensors, {{"loopvla.source", "policy"}});
  if (args.trace) print_trace(tensors);
  std::sort(step_ms.begin(), step_ms.end());
  std::printf("wrote %s (%zu tensors); open %.2f ms, step %.2f ms (median of %d, %d threads)", args.output.c_str(), tensors.size(), open_ms,
              step_ms[step_ms.size() / 2], args.repeat, threads);
  if (args.check_weights) std::printf("; weights checksum ok (%.2f ms)", check_ms);
  std::printf("\n");
  return 0;
}

}  // namespace

int main(int argc, char** argv) {
  try {
    return run(argc, argv);
  } catch (const InputError& e) {
    std::fprintf(stderr, "policy: error: %s\n", e.what());
    return 2;
  } catch (const std::exception& e) {
    std::fprintf(stderr, "policy: internal error: %s\n", e.what());
    return 70;
  }
}
