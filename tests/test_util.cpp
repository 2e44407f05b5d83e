#include "tests/test_util.h"

#include <sys/wait.h>
#include <unistd.h>

#include <algorithm>
#include <array>
#include <cmath>
#include <cstdio>
#include <cstring>
#include <filesystem>
#include <fstream>
#include <sstream>
#include <stdexcept>

#include "interpreter/model_inputs.h"
#include "runtime/random.h"

namespace loopvla::test {
namespace fs = std::filesystem;

ScratchDir::ScratchDir() {
  std::string pattern = (fs::temp_directory_path() / "loopvla-test-XXXXXX").string();
  if (::mkdtemp(pattern.data()) == nullptr) throw std::runtime_error("mkdtemp failed");
  path_ = pattern;
}

ScratchDir::~ScratchDir() {
  std::error_code ec;
  fs::remove_all(path_, ec);
}

std::string data_path(const std::string& relative) { return std::string(LOOPVLA_TEST_DATA) + "/" + relative; }

void write_bytes(const std::string& path, const std::vector<uint8_t>& bytes) {
  std::ofstream out(path, std::ios::binary);
  out.write(reinterpret_cast<const char*>(bytes.data()), static_cast<std::streamsize>(bytes.size()));
}

std::vector<uint8_t> read_bytes(const std::string& path) {
  std::ifstream in(path, std::ios::binary);
  return {std::istreambuf_iterator<char>(in), std::istreambuf_iterator<char>()};
}

std::string read_text(const std::string& path) {
  std::ifstream in(path, std::ios::binary);
  std::stringstream s;
  s << in.rdbuf();
  return s.str();
}

std::vector<uint8_t> safetensors_image(const std::string& header, size_t data_bytes) {
  std::vector<uint8_t> out(8 + header.size() + data_bytes);
  for (size_t i = 0; i < 8; ++i) out[i] = static_cast<uint8_t>((header.size() >> (8 * i)) & 0xff);
  std::copy(header.begin(), header.end(), out.begin() + 8);
  for (size_t i = 0; i < data_bytes; ++i) out[8 + header.size() + i] = static_cast<uint8_t>(i * 7 + 1);
  return out;
}

CommandResult run_cli(const std::string& arguments) { return run_command(std::string(LOOPVLA_CLI) + " " + arguments); }

CommandResult run_command(const std::string& command_line) {
  const std::string command = command_line + " 2>&1";
  CommandResult result;
  FILE* pipe = ::popen(command.c_str(), "r");
  if (pipe == nullptr) throw std::runtime_error("popen failed");
  std::array<char, 4096> buffer;
  size_t n;
  while ((n = std::fread(buffer.data(), 1, buffer.size(), pipe)) > 0) result.output.append(buffer.data(), n);
  const int status = ::pclose(pipe);
  result.exit_code = WIFEXITED(status) ? WEXITSTATUS(status) : -1;
  return result;
}

std::map<std::string, HostTensor> small_loop_inputs(const Graph& g, uint64_t seed) {
  SplitMix64 rng(seed);
  std::vector<int64_t> ids;
  for (int i = 0; i < 48; ++i) ids.push_back(static_cast<int64_t>(rng.next() % 1000));
  ids.insert(ids.end(), 8, 1022);  // action placeholders (vocab - 2)
  ids.insert(ids.end(), 3, 1023);  // sufficiency placeholders (vocab - 1)
  std::map<std::string, HostTensor> in = {{"input_ids", HostTensor::ints({static_cast<int64_t>(ids.size())}, ids)}};
  complete_inputs(g, in);
  return in;
}

std::vector<float> random_values(size_t n, uint64_t seed, float scale) {
  SplitMix64 rng(seed);
  std::vector<float> v(n);
  for (float& x : v) x = scale * rng.uniform_pm1();
  return v;
}

bool same_bits(const std::vector<float>& a, const std::vector<float>& b) {
  return a.size() == b.size() && (a.empty() || std::memcmp(a.data(), b.data(), a.size() * sizeof(float)) == 0);
}

double max_relative_error(const HostTensor& a, const HostTensor& b) {
  double worst = 0, scale = 1e-30;
  for (size_t i = 0; i < a.f32.size(); ++i) {
    worst = std::max(worst, static_cast<double>(std::abs(a.f32[i] - b.f32[i])));
    scale = std::max(scale, static_cast<double>(std::abs(a.f32[i])));
  }
  return worst / scale;
}

double cosine(const HostTensor& a, const HostTensor& b) {
  double dot = 0, na = 0, nb = 0;
  for (size_t i = 0; i < a.f32.size(); ++i) {
    dot += static_cast<double>(a.f32[i]) * b.f32[i];
    na += static_cast<double>(a.f32[i]) * a.f32[i];
    nb += static_cast<double>(b.f32[i]) * b.f32[i];
  }
  return dot / std::sqrt(na * nb);
}

}  // namespace loopvla::test
