// Conversions checked over every bit pattern against formulas written from the format definitions
// (value = (-1)^s * 2^(e - bias) * 1.m, subnormals 2^(1 - bias) * 0.m), not from the bit tricks
// the implementation uses.
#include <gtest/gtest.h>

#include <cmath>
#include <cstring>
#include <vector>

#include "runtime/dtype.h"

namespace loopvla {
namespace {

uint32_t bits_of(float f) {
  uint32_t b;
  std::memcpy(&b, &f, 4);
  return b;
}

// Reference decoder for a binary float format with `e_bits` exponent and `m_bits` mantissa bits.
// `ieee_specials`: the all-ones exponent means inf/NaN; otherwise only all-ones exponent and
// all-ones mantissa is NaN (E4M3FN).
double reference_value(uint32_t bits, int e_bits, int m_bits, bool ieee_specials) {
  const uint32_t sign = (bits >> (e_bits + m_bits)) & 1u;
  const uint32_t e = (bits >> m_bits) & ((1u << e_bits) - 1);
  const uint32_t m = bits & ((1u << m_bits) - 1);
  const int bias = (1 << (e_bits - 1)) - 1;
  const uint32_t e_max = (1u << e_bits) - 1;
  double magnitude;
  if (ieee_specials && e == e_max) {
    magnitude = m == 0 ? INFINITY : NAN;
  } else if (!ieee_specials && e == e_max && m == (1u << m_bits) - 1) {
    magnitude = NAN;
  } else if (e == 0) {
    magnitude = std::ldexp(static_cast<double>(m), 1 - bias - m_bits);
  } else {
    magnitude = std::ldexp(static_cast<double>((1u << m_bits) + m), static_cast<int>(e) - bias - m_bits);
  }
  return sign ? -magnitude : magnitude;
}

void expect_same(float got, double want, uint32_t pattern) {
  if (std::isnan(want)) {
    EXPECT_TRUE(std::isnan(got)) << "pattern 0x" << std::hex << pattern;
  } else {
    EXPECT_EQ(bits_of(got), bits_of(static_cast<float>(want))) << "pattern 0x" << std::hex << pattern;
  }
}

TEST(DType, F16EveryBitPattern) {
  for (uint32_t h = 0; h < 65536; ++h) expect_same(f16_to_f32(static_cast<uint16_t>(h)), reference_value(h, 5, 10, true), h);
}

TEST(DType, BF16EveryBitPattern) {
  for (uint32_t h = 0; h < 65536; ++h) expect_same(bf16_to_f32(static_cast<uint16_t>(h)), reference_value(h, 8, 7, true), h);
}

TEST(DType, F8E4M3EveryBitPattern) {
  for (uint32_t b = 0; b < 256; ++b) expect_same(f8e4m3_to_f32(static_cast<uint8_t>(b)), reference_value(b, 4, 3, false), b);
  EXPECT_EQ(f8e4m3_to_f32(0x7e), 448.0f);  // the format's largest finite value
}

TEST(DType, F8E5M2EveryBitPattern) {
  for (uint32_t b = 0; b < 256; ++b) expect_same(f8e5m2_to_f32(static_cast<uint8_t>(b)), reference_value(b, 5, 2, true), b);
  EXPECT_EQ(f8e5m2_to_f32(0x7b), 57344.0f);
}

TEST(DType, F16RoundTripsEveryFiniteValue) {
  for (uint32_t h = 0; h < 65536; ++h) {
    const float f = f16_to_f32(static_cast<uint16_t>(h));
    if (std::isnan(f)) {
      EXPECT_TRUE(std::isnan(f16_to_f32(f32_to_f16(f))));
    } else {
      EXPECT_EQ(f32_to_f16(f), h) << "pattern " << h;
    }
  }
}

// Between each pair of neighbouring positive halves the exact midpoint goes to the even one, and
// the float just above / below it goes up / down.
TEST(DType, F16RoundsToNearestEvenAtEveryMidpoint) {
  for (uint16_t h = 0; h < 0x7bff; ++h) {
    const double lo = f16_to_f32(h), hi = f16_to_f32(static_cast<uint16_t>(h + 1));
    const float mid = static_cast<float>((lo + hi) / 2);  // exact: halves have 11 significant bits
    const uint16_t even = (h & 1) ? static_cast<uint16_t>(h + 1) : h;
    ASSERT_EQ(f32_to_f16(mid), even) << h;
    ASSERT_EQ(f32_to_f16(std::nextafter(mid, INFINITY)), h + 1) << h;
    ASSERT_EQ(f32_to_f16(std::nextafter(mid, 0.0f)), h) << h;
    ASSERT_EQ(f32_to_f16(-mid), even | 0x8000) << h;
  }
  EXPECT_EQ(f32_to_f16(65519.99f), 0x7bff);
  EXPECT_EQ(f32_to_f16(65520.0f), 0x7c00);
  EXPECT_EQ(f32_to_f16(1e10f), 0x7c00);
  EXPECT_EQ(f32_to_f16(-INFINITY), 0xfc00);
}

TEST(DType, BF16RoundsToNearestEvenAtEveryMidpoint) {
  for (uint32_t h = 0; h < 0x7f7f; ++h) {
    const uint32_t mid_bits = (h << 16) | 0x8000u;
    float mid;
    std::memcpy(&mid, &mid_bits, 4);
    const uint32_t even = (h & 1) ? h + 1 : h;
    ASSERT_EQ(f32_to_bf16(mid), even) << h;
    ASSERT_EQ(f32_to_bf16(std::nextafter(mid, INFINITY)), h + 1) << h;
    ASSERT_EQ(f32_to_bf16(std::nextafter(mid, 0.0f)), h) << h;
    ASSERT_EQ(bf16_to_f32(f32_to_bf16(bf16_to_f32(static_cast<uint16_t>(h)))), bf16_to_f32(static_cast<uint16_t>(h)));
  }
  EXPECT_TRUE(std::isnan(bf16_to_f32(f32_to_bf16(NAN))));
}

TEST(DType, NamesAndSizesRoundTrip) {
  for (size_t i = 0; i < static_cast<size_t>(DType::kCount); ++i) {
    const auto t = static_cast<DType>(i);
    EXPECT_EQ(parse_dtype(dtype_name(t)), t);
  }
  EXPECT_EQ(dtype_size(DType::kBF16), 2u);
  EXPECT_EQ(dtype_size(DType::kF8E4M3), 1u);
  EXPECT_EQ(dtype_size(DType::kI64), 8u);
  EXPECT_FALSE(parse_dtype("F4").has_value());
  EXPECT_FALSE(parse_dtype("f32").has_value());
}

TEST(DType, FindNonFiniteLocatesTheFirstBadElement) {
  std::vector<float> values(10000, 1.5f);
  const auto bytes = [&] { return std::as_bytes(std::span(values)); };
  EXPECT_FALSE(find_non_finite(DType::kF32, bytes()).has_value());
  values[7777] = NAN;
  values[9000] = INFINITY;
  EXPECT_EQ(find_non_finite(DType::kF32, bytes()), 7777u);

  std::vector<uint16_t> halves(5000, f32_to_bf16(2.0f));
  halves[4999] = f32_to_bf16(-INFINITY);
  EXPECT_EQ(find_non_finite(DType::kBF16, std::as_bytes(std::span(halves))), 4999u);
  EXPECT_FALSE(find_non_finite(DType::kI32, std::as_bytes(std::span(halves))).has_value());
  const uint8_t e4m3[] = {0x00, 0x7e, 0xfe, 0xff};
  EXPECT_EQ(find_non_finite(DType::kF8E4M3, std::as_bytes(std::span(e4m3))), 3u);
}

TEST(DType, ConvertToF32MatchesScalarConversions) {
  std::vector<uint16_t> halves;
  for (uint32_t h = 0; h < 65536; h += 7) halves.push_back(static_cast<uint16_t>(h));
  std::vector<float> out(halves.size());
  convert_to_f32(DType::kF16, reinterpret_cast<const std::byte*>(halves.data()), out.data(), halves.size());
  for (size_t i = 0; i < halves.size(); ++i) {
    const float want = f16_to_f32(halves[i]);
    if (!std::isnan(want)) {
      ASSERT_EQ(out[i], want);
    }
  }
}

}  // namespace
}  // namespace loopvla
