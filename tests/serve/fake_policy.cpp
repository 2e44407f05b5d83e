#include "tests/serve/fake_policy.h"

#include <stdexcept>
#include <thread>

namespace loopvla::serve::test {
namespace {

std::uint64_t byte_sum(const std::uint8_t* bytes, std::size_t count) {
  std::uint64_t sum = 0;
  for (std::size_t i = 0; i < count; ++i) sum += bytes[i];
  return sum;
}

std::uint64_t image_sum(const ImageView& image) {
  return byte_sum(image.pixels, static_cast<std::size_t>(image.height) * static_cast<std::size_t>(image.width) * 3);
}

// Marks the handler busy for its duration; a second entry while busy is an overlap.
class InsideGuard {
 public:
  InsideGuard(std::atomic<int>& inside, std::atomic<bool>& overlap_seen) : inside_(inside) {
    if (inside_.fetch_add(1) != 0) overlap_seen = true;
  }
  ~InsideGuard() { inside_.fetch_sub(1); }
  InsideGuard(const InsideGuard&) = delete;
  InsideGuard& operator=(const InsideGuard&) = delete;

 private:
  std::atomic<int>& inside_;
};

}  // namespace

float fake_action(std::uint64_t image0_sum, std::uint64_t image1_sum, std::uint64_t lang_sum, int step, int dim) {
  std::uint64_t key = image0_sum + 3 * image1_sum + 7 * lang_sum + 11 * static_cast<std::uint64_t>(step) +
                      13 * static_cast<std::uint64_t>(dim);
  return static_cast<float>(static_cast<double>(key % 1000) / 1000.0 - 0.5);
}

void FakePolicy::operator()(std::span<const ServeExample> examples, ServeResult& result) {
  InsideGuard guard(inside_, overlap_seen_);
  if (delay_.count() > 0) std::this_thread::sleep_for(delay_);

  const auto batch = static_cast<std::int64_t>(examples.size());
  const std::int64_t actions_shape[] = {batch, kChunk, kActionDim};
  const std::int64_t halting_shape[] = {batch, kHaltingEntries};
  const std::int64_t batch_shape[] = {batch};
  const std::int64_t one[] = {1};
  result.normalized_actions.resize(examples.size() * kChunk * kActionDim);
  result.actions_shape.assign(std::begin(actions_shape), std::end(actions_shape));
  std::span<float> unnormalized = result.extra("unnormalized_actions").resize_f32(actions_shape);
  std::span<float> halting = result.extra("halting_p").resize_f32(halting_shape);
  std::span<std::int32_t> iterations = result.extra("iterations_run").resize_i32(batch_shape);
  result.extra("overlap").resize_i32(one)[0] = overlap_seen_ ? 1 : 0;

  for (std::size_t b = 0; b < examples.size(); ++b) {
    const ServeExample& example = examples[b];
    if (example.lang == "raise") throw std::runtime_error("fake policy refuses the instruction 'raise'");
    std::uint64_t lang_sum = byte_sum(reinterpret_cast<const std::uint8_t*>(example.lang.data()), example.lang.size());
    std::uint64_t sums[2] = {0, 0};
    for (std::size_t v = 0; v < example.images.size() && v < 2; ++v) sums[v] = image_sum(example.images[v]);
    for (int t = 0; t < kChunk; ++t) {
      for (int j = 0; j < kActionDim; ++j) {
        std::size_t index = (b * kChunk + static_cast<std::size_t>(t)) * kActionDim + static_cast<std::size_t>(j);
        result.normalized_actions[index] = fake_action(sums[0], sums[1], lang_sum, t, j);
        unnormalized[index] = 2.0f * result.normalized_actions[index];
      }
    }
    for (int k = 0; k < kHaltingEntries; ++k) {
      halting[b * kHaltingEntries + static_cast<std::size_t>(k)] = 1.0f / static_cast<float>(k + 2);
    }
    iterations[b] = static_cast<std::int32_t>(lang_sum % 8 + 1);
  }
}

}  // namespace loopvla::serve::test
