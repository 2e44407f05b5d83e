// The reader against a generated suite of malformed files: one per rule, each expected to fail
// with its own message; and the edge cases the reference implementation accepts.
#include <gtest/gtest.h>

#include <string>

#include "runtime/io/safetensors.h"
#include "runtime/error.h"
#include "tests/test_util.h"

namespace loopvla {
namespace {

using test::safetensors_image;

SafetensorsHeader parse(const std::vector<uint8_t>& image) {
  return parse_safetensors(std::as_bytes(std::span(image)), "test.safetensors");
}

std::string error_of(const std::vector<uint8_t>& image) {
  try {
    parse(image);
  } catch (const InputError& e) {
    return e.what();
  }
  return "(no error)";
}

const std::string kOneF32 = R"("a":{"dtype":"F32","shape":[2],"data_offsets":[0,8]})";

struct BadCase {
  const char* rule;
  std::vector<uint8_t> image;
  const char* expected;  // substring of the message
};

std::vector<BadCase> bad_cases() {
  auto with_length = [](uint64_t length, size_t total) {
    std::vector<uint8_t> v(total, ' ');
    for (int i = 0; i < 8; ++i) v[static_cast<size_t>(i)] = static_cast<uint8_t>((length >> (8 * i)) & 0xff);
    return v;
  };
  std::vector<uint8_t> bad_utf8 = safetensors_image("{\"a\xff\":1}", 0);
  std::vector<uint8_t> overlong_utf8 = safetensors_image("{\"\xc0\xaf\":1}", 0);
  return {
      {"shorter than the length field", {1, 2, 3}, "too short for the 8-byte header length"},
      {"header length over the limit", with_length(100'000'001, 16), "exceeds the limit of 100000000"},
      {"header length past the end", with_length(64, 40), "runs past the end"},
      {"header not UTF-8", bad_utf8, "not valid UTF-8"},
      {"overlong UTF-8", overlong_utf8, "not valid UTF-8"},
      {"header not JSON", safetensors_image("{\"a\":", 0), "not valid JSON"},
      {"number too large for a double (fuzzer find)", safetensors_image(R"({"a":4e44444})", 0), "not valid JSON"},
      {"header not an object", safetensors_image("[1,2]", 0), "header JSON is not an object"},
      {"trailing garbage after JSON", safetensors_image("{} x", 0), "not valid JSON"},
      {"metadata not an object", safetensors_image(R"({"__metadata__":[1]})", 0), "__metadata__ must be an object"},
      {"metadata value not a string", safetensors_image(R"({"__metadata__":{"k":1}})", 0), "__metadata__ value for 'k'"},
      {"tensor entry not an object", safetensors_image(R"({"a":3})", 0), "tensor 'a': entry is not an object"},
      {"unknown dtype", safetensors_image(R"({"a":{"dtype":"F31","shape":[],"data_offsets":[0,4]}})", 4), "unknown dtype 'F31'"},
      {"dtype missing", safetensors_image(R"({"a":{"shape":[],"data_offsets":[0,4]}})", 4), "missing string field 'dtype'"},
      {"shape missing", safetensors_image(R"({"a":{"dtype":"F32","data_offsets":[0,4]}})", 4), "missing array field 'shape'"},
      {"offsets missing", safetensors_image(R"({"a":{"dtype":"F32","shape":[]}})", 4), "data_offsets"},
      {"offsets not a pair", safetensors_image(R"({"a":{"dtype":"F32","shape":[],"data_offsets":[0,4,8]}})", 4), "[begin, end]"},
      {"negative dimension", safetensors_image(R"({"a":{"dtype":"F32","shape":[-1],"data_offsets":[0,4]}})", 4), "shape must hold non-negative integers"},
      {"fractional dimension", safetensors_image(R"({"a":{"dtype":"F32","shape":[1.0],"data_offsets":[0,4]}})", 4), "shape must hold non-negative integers"},
      {"negative offset", safetensors_image(R"({"a":{"dtype":"F32","shape":[1],"data_offsets":[-4,0]}})", 4), "data_offsets must hold non-negative integers"},
      {"element count overflow", safetensors_image(R"({"a":{"dtype":"F32","shape":[4294967296,4294967296],"data_offsets":[0,4]}})", 4), "element count overflows"},
      {"byte size overflow", safetensors_image(R"({"a":{"dtype":"F64","shape":[4611686018427387904],"data_offsets":[0,4]}})", 4), "byte size overflows"},
      {"size does not match offsets", safetensors_image(R"({"a":{"dtype":"F32","shape":[3],"data_offsets":[0,8]}})", 8), "need 12 bytes but data_offsets span 8"},
      {"end before begin", safetensors_image(R"({"a":{"dtype":"F32","shape":[0],"data_offsets":[8,4]}})", 8), "is before begin"},
      {"gap before the first tensor", safetensors_image(R"({"a":{"dtype":"F32","shape":[1],"data_offsets":[4,8]}})", 8), "(gap)"},
      {"gap between tensors", safetensors_image(R"({"a":{"dtype":"F32","shape":[1],"data_offsets":[0,4]},"b":{"dtype":"F32","shape":[1],"data_offsets":[8,12]}})", 12), "tensor 'b': data_offsets begin 8 should be 4 (gap)"},
      {"overlapping tensors", safetensors_image(R"({"a":{"dtype":"F32","shape":[2],"data_offsets":[0,8]},"b":{"dtype":"F32","shape":[1],"data_offsets":[4,8]}})", 8), "(overlap)"},
      {"data shorter than offsets", safetensors_image("{" + kOneF32 + "}", 4), "tensor data ends at byte 8 of a 4-byte data buffer"},
      {"bytes after the last tensor", safetensors_image("{" + kOneF32 + "}", 12), "tensor data ends at byte 8 of a 12-byte data buffer"},
      {"duplicate tensor name", safetensors_image("{" + kOneF32 + "," + kOneF32 + "}", 8), "has the key 'a' twice"},
      {"duplicate metadata key", safetensors_image(R"({"__metadata__":{"k":"1","k":"2"}})", 0), "has the key 'k' twice"},
      {"nesting deeper than a header", safetensors_image(R"({"a":{"dtype":"F32","shape":[[[1]]],"data_offsets":[0,4]}})", 4), "nests deeper"},
  };
}

TEST(SafetensorsReader, RejectsEveryMalformedCaseWithItsOwnMessage) {
  for (const BadCase& c : bad_cases()) {
    const std::string message = error_of(c.image);
    EXPECT_NE(message.find(c.expected), std::string::npos) << c.rule << ": got \"" << message << "\"";
    EXPECT_EQ(message.rfind("test.safetensors: ", 0), 0u) << c.rule << ": message must name the file";
  }
}

TEST(SafetensorsReader, AcceptsScalarZeroSizedUnpaddedAndWhitespace) {
  const std::string header = "\n  {" + std::string(R"("s":{"dtype":"F32","shape":[],"data_offsets":[0,4]},)") +
                             R"("z":{"dtype":"BF16","shape":[0,3],"data_offsets":[4,4]},)" +
                             R"("b":{"dtype":"U8","shape":[3],"data_offsets":[4,7]}})" + "  \t";
  ASSERT_NE(header.size() % 8, 0u) << "the case must exercise an unpadded header";
  const auto image = safetensors_image(header, 7);
  const SafetensorsHeader h = parse(image);
  ASSERT_EQ(h.tensors.size(), 3u);
  EXPECT_TRUE(h.find("s")->shape.empty());
  EXPECT_EQ(h.find("s")->element_count(), 1);
  EXPECT_EQ(h.find("z")->byte_size(), 0u);
  EXPECT_EQ(h.find("b")->dtype, DType::kU8);
  EXPECT_EQ(h.data_start, 8 + header.size());
}

TEST(SafetensorsReader, AcceptsEmptyHeaderAndMetadataOnly) {
  EXPECT_TRUE(parse(safetensors_image("{}", 0)).tensors.empty());
  const auto h = parse(safetensors_image(R"({"__metadata__":{"format":"pt","k":"v"}})", 0));
  EXPECT_EQ(h.metadata.at("format"), "pt");
  EXPECT_EQ(h.metadata.size(), 2u);
}

TEST(SafetensorsReader, AcceptsEveryDtypeName) {
  for (size_t i = 0; i < static_cast<size_t>(DType::kCount); ++i) {
    const auto t = static_cast<DType>(i);
    const std::string size = std::to_string(dtype_size(t));
    const std::string header = "{\"x\":{\"dtype\":\"" + std::string(dtype_name(t)) + "\",\"shape\":[1],\"data_offsets\":[0," + size + "]}}";
    EXPECT_EQ(parse(safetensors_image(header, dtype_size(t))).tensors.at(0).dtype, t) << dtype_name(t);
  }
}

TEST(SafetensorsReader, ZeroSizedTensorsMaySitAnywhere) {
  const std::string header = R"({"a":{"dtype":"F32","shape":[1],"data_offsets":[0,4]},"e":{"dtype":"F32","shape":[0],"data_offsets":[4,4]},)"
                             R"("b":{"dtype":"F32","shape":[1],"data_offsets":[4,8]},"f":{"dtype":"F32","shape":[0],"data_offsets":[0,0]}})";
  EXPECT_EQ(parse(safetensors_image(header, 8)).tensors.size(), 4u);
}

TEST(SafetensorsFile, MapsDataWithoutCopying) {
  test::ScratchDir dir;
  const std::string path = dir.file("t.safetensors");
  test::write_bytes(path, safetensors_image("{" + kOneF32 + "}", 8));
  const SafetensorsFile file(path);
  const auto data = file.data(*file.find("a"));
  EXPECT_EQ(data.size(), 8u);
  EXPECT_EQ(data.data(), file.mapping().bytes().data() + file.header().data_start);
  EXPECT_EQ(static_cast<uint8_t>(data[0]), 1);
}

TEST(SafetensorsFile, MissingFileNamesThePath) {
  try {
    SafetensorsFile("/nonexistent/x.safetensors");
    FAIL();
  } catch (const InputError& e) {
    EXPECT_NE(std::string(e.what()).find("/nonexistent/x.safetensors: cannot open"), std::string::npos);
  }
}

}  // namespace
}  // namespace loopvla
