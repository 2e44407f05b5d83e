#include <gtest/gtest.h>

#include <cstring>
#include <filesystem>

#include "runtime/io/safetensors.h"
#include "runtime/io/safetensors_writer.h"
#include "runtime/error.h"
#include "tests/test_util.h"

namespace loopvla {
namespace {

TEST(SafetensorsWriter, RoundTripsSortedPaddedWithMetadata) {
  test::ScratchDir dir;
  const std::string path = dir.file("out.safetensors");
  const std::vector<float> a = {1.0f, -2.0f, 3.5f};
  const std::vector<uint16_t> b = {0x3f80, 0x4000};
  write_safetensors(path,
                    {tensor_from_bytes("zeta", DType::kF32, {3}, std::as_bytes(std::span(a))),
                     tensor_from_bytes("alpha", DType::kBF16, {1, 2}, std::as_bytes(std::span(b))),
                     tensor_from_bytes("empty", DType::kF32, {0}, {})},
                    {{"loopvla.format", "1"}});
  const SafetensorsFile file(path);
  ASSERT_EQ(file.tensors().size(), 3u);
  EXPECT_EQ(file.header().data_start % 8, 0u);
  EXPECT_EQ(file.metadata().at("loopvla.format"), "1");
  // Sorted by name: alpha's data comes first.
  EXPECT_EQ(file.find("alpha")->begin, 0u);
  EXPECT_EQ(file.find("zeta")->begin, 4u);
  const auto z = file.data(*file.find("zeta"));
  EXPECT_EQ(std::memcmp(z.data(), a.data(), 12), 0);
  // Padding is spaces, so the header stays valid JSON for every reader.
  const auto raw = test::read_bytes(path);
  EXPECT_EQ(raw[file.header().data_start - 1], ' ');
}

TEST(SafetensorsWriter, FailedWriteLeavesNoFile) {
  test::ScratchDir dir;
  const std::string path = dir.file("out.safetensors");
  TensorToWrite failing{"x", DType::kF32, {4}, [](const ByteSink&) { throw InputError("source went away"); }};
  EXPECT_THROW(write_safetensors(path, {failing}), InputError);
  EXPECT_TRUE(std::filesystem::is_empty(dir.path())) << "no output and no temporary may remain";
}

// File ranges (copied by the kernel on one lane) and producers (on the other) interleave by name;
// each lands at its own offset. The producer emits several MiB in odd-sized chunks.
TEST(SafetensorsWriter, FileCopiesAndProducersLandAtTheirOffsets) {
  test::ScratchDir dir;
  std::vector<float> a(1000), c(3), e(size_t{1} << 19);  // e: 2 MiB in one chunk, written directly
  for (size_t i = 0; i < a.size(); ++i) a[i] = static_cast<float>(i) * 0.5f;
  for (size_t i = 0; i < c.size(); ++i) c[i] = -static_cast<float>(i);
  for (size_t i = 0; i < e.size(); ++i) e[i] = static_cast<float>(i % 4099);
  write_safetensors(dir.file("source.safetensors"), {tensor_from_bytes("a", DType::kF32, {1000}, std::as_bytes(std::span(a))),
                                                     tensor_from_bytes("c", DType::kF32, {3}, std::as_bytes(std::span(c)))});
  const SafetensorsFile source(dir.file("source.safetensors"));
  constexpr int64_t kBig = (int64_t{3} << 20) + 5;  // floats: over 12 MiB, chunks of 7777 floats
  auto big = [](const ByteSink& sink) {
    std::vector<float> chunk;
    for (int64_t i = 0; i < kBig;) {
      chunk.clear();
      for (int64_t k = 0; k < 7777 && i < kBig; ++k, ++i) chunk.push_back(static_cast<float>(i % 1000003));
      sink(std::as_bytes(std::span(chunk)));
    }
  };
  const auto& file = source.mapping();
  write_safetensors(dir.file("out.safetensors"),
                    {tensor_from_file("c_copied", DType::kF32, {3}, file, source.data(*source.find("c"))),
                     TensorToWrite{"b_produced", DType::kF32, {kBig}, big},
                     tensor_from_file("a_copied", DType::kF32, {1000}, file, source.data(*source.find("a"))),
                     tensor_from_bytes("d_bytes", DType::kF32, {3}, std::as_bytes(std::span(c))),
                     tensor_from_bytes("e_big_bytes", DType::kF32, {static_cast<int64_t>(e.size())}, std::as_bytes(std::span(e)))});
  const SafetensorsFile out(dir.file("out.safetensors"));
  auto floats = [&](const char* name) {
    const auto bytes = out.data(*out.find(name));
    std::vector<float> v(bytes.size() / 4);
    std::memcpy(v.data(), bytes.data(), bytes.size());
    return v;
  };
  EXPECT_EQ(floats("a_copied"), a);
  EXPECT_EQ(floats("c_copied"), c);
  EXPECT_EQ(floats("d_bytes"), c);
  EXPECT_EQ(floats("e_big_bytes"), e);
  const auto b = floats("b_produced");
  ASSERT_EQ(static_cast<int64_t>(b.size()), kBig);
  for (int64_t i = 0; i < kBig; i += 4099) ASSERT_EQ(b[static_cast<size_t>(i)], static_cast<float>(i % 1000003)) << i;
  EXPECT_EQ(b.back(), static_cast<float>((kBig - 1) % 1000003));
}

TEST(SafetensorsWriter, ProducerWithTheWrongByteCountLeavesNoFile) {
  test::ScratchDir dir;
  const std::vector<float> five(5, 1.0f);
  for (size_t emitted : {3u, 5u}) {
    TensorToWrite wrong{"x", DType::kF32, {4}, [&](const ByteSink& sink) { sink(std::as_bytes(std::span(five.data(), emitted))); }};
    EXPECT_THROW(write_safetensors(dir.file("o.safetensors"), {wrong}), std::logic_error) << emitted << " floats";
    EXPECT_TRUE(std::filesystem::is_empty(dir.path()));
  }
}

TEST(SafetensorsWriter, RejectsDuplicateNames) {
  test::ScratchDir dir;
  const std::vector<float> v = {1.0f};
  const auto t = tensor_from_bytes("x", DType::kF32, {1}, std::as_bytes(std::span(v)));
  EXPECT_THROW(write_safetensors(dir.file("o.safetensors"), {t, t}), InputError);
  EXPECT_TRUE(std::filesystem::is_empty(dir.path()));
}

}  // namespace
}  // namespace loopvla
