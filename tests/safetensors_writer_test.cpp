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

TEST(SafetensorsWriter, RejectsDuplicateNames) {
  test::ScratchDir dir;
  const std::vector<float> v = {1.0f};
  const auto t = tensor_from_bytes("x", DType::kF32, {1}, std::as_bytes(std::span(v)));
  EXPECT_THROW(write_safetensors(dir.file("o.safetensors"), {t, t}), InputError);
  EXPECT_TRUE(std::filesystem::is_empty(dir.path()));
}

}  // namespace
}  // namespace loopvla
