// The tokenizer's costs on the real Qwen3 tokenizer.json (11 MB): load time, encode time of the
// ~200-token LoopOFT LIBERO policy prompt (two 256x256 views, cases.jsonl), and the loaded
// tokenizer's heap against the file's size (glibc mallinfo2 before and after loading).
//   bench_tokenizer [TOKENIZER_DIR] [google-benchmark flags]
#include <benchmark/benchmark.h>
#include <malloc.h>

#include <chrono>
#include <cstdio>
#include <filesystem>
#include <string>

#include "runtime/tokenizer/qwen3_vl_prompt.h"
#include "runtime/tokenizer/tokenizer.h"

namespace {

std::string g_dir = LOOPVLA_TOKENIZER_DIR;

const loopvla::tokenizer::Tokenizer& tokenizer() {
  static const loopvla::tokenizer::Tokenizer t = loopvla::tokenizer::Tokenizer::load(g_dir);
  return t;
}

// The LoopOFT LIBERO instruction, with StarVLA's action suffix, wrapped in its CoT prompt.
const std::string kInstruction =
    "Your task is put both the alphabet soup and the tomato sauce in the basket Please predict the next 8 robot "
    "actions: <action>\xf0\x9f\x94\x8d\xf0\x9f\x94\x8d\xf0\x9f\x94\x8d\xf0\x9f\x94\x8d\xf0\x9f\x94\x8d\xf0\x9f\x94"
    "\x8d\xf0\x9f\x94\x8d\xf0\x9f\x94\x8d<action>.. To identify the key objects for your task. Locate their "
    "bounding boxes in [x1,y1,x2,y2] format.";

void BM_Load(benchmark::State& state) {
  for (auto _ : state) benchmark::DoNotOptimize(loopvla::tokenizer::Tokenizer::load(g_dir));
}
BENCHMARK(BM_Load)->Unit(benchmark::kMillisecond)->MinTime(2.0);

void BM_EncodePolicyPrompt(benchmark::State& state) {
  const std::vector<int64_t> views = {64, 64};
  const std::string prompt = loopvla::tokenizer::render_qwen3_vl_prompt(kInstruction, views);
  size_t ids = 0;
  for (auto _ : state) {
    const auto encoded = tokenizer().encode(prompt);
    ids = encoded.size();
    benchmark::DoNotOptimize(encoded.data());
  }
  state.counters["ids"] = static_cast<double>(ids);
}
BENCHMARK(BM_EncodePolicyPrompt)->Unit(benchmark::kMicrosecond);

// The instruction alone, without added tokens: the regex and BPE share of the prompt's cost.
void BM_EncodeInstruction(benchmark::State& state) {
  for (auto _ : state) benchmark::DoNotOptimize(tokenizer().encode(kInstruction).data());
}
BENCHMARK(BM_EncodeInstruction)->Unit(benchmark::kMicrosecond);

// Bytes in use: small chunks plus the big ones glibc maps on their own.
size_t heap_in_use() {
  const struct mallinfo2 m = mallinfo2();
  return m.uordblks + m.hblkhd;
}

void report_heap_and_first_encode() {
  const size_t before = heap_in_use();
  const auto start = std::chrono::steady_clock::now();
  {
    const auto t = loopvla::tokenizer::Tokenizer::load(g_dir);
    const auto loaded = std::chrono::steady_clock::now();
    const size_t heap = heap_in_use() - before;
    const auto file = std::filesystem::file_size(std::filesystem::path(g_dir) / "tokenizer.json");
    const std::vector<int64_t> views = {64, 64};
    const auto cold_start = std::chrono::steady_clock::now();
    const size_t ids = loopvla::tokenizer::policy_input_ids(t, kInstruction, {views, {}, {}}).size();
    const auto cold_end = std::chrono::steady_clock::now();
    std::printf("tokenizer.json %.1f MB; loaded tokenizer heap %.1f MB (%.2fx the file)\n",
                static_cast<double>(file) / 1e6, static_cast<double>(heap) / 1e6,
                static_cast<double>(heap) / static_cast<double>(file));
    std::printf("one load %.1f ms; first encode of the %zu-id policy prompt (cold word cache) %.1f us\n",
                std::chrono::duration<double, std::milli>(loaded - start).count(), ids,
                std::chrono::duration<double, std::micro>(cold_end - cold_start).count());
  }
}

}  // namespace

int main(int argc, char** argv) {
  if (argc > 1 && argv[1][0] != '-') {
    g_dir = argv[1];
    --argc;
    ++argv;
  }
  report_heap_and_first_encode();
  benchmark::Initialize(&argc, argv);
  benchmark::RunSpecifiedBenchmarks();
  benchmark::Shutdown();
  return 0;
}
