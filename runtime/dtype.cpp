#include "runtime/dtype.h"

#include <algorithm>
#include <cmath>
#include <limits>
#include <stdexcept>
#include <string>
#include <cstring>

namespace loopvla {
namespace {

float bits_to_f32(uint32_t bits) {
  float f;
  std::memcpy(&f, &bits, sizeof f);
  return f;
}

uint32_t f32_to_bits(float f) {
  uint32_t bits;
  std::memcpy(&bits, &f, sizeof bits);
  return bits;
}

template <typename Bits>
Bits load(const std::byte* p) {
  Bits v;
  std::memcpy(&v, p, sizeof v);
  return v;
}

// Replicates a lane value across a 64-bit word.
template <typename Bits>
constexpr uint64_t broadcast(Bits lane) {
  uint64_t word = 0;
  for (size_t i = 0; i < 8 / sizeof(Bits); ++i) word |= static_cast<uint64_t>(lane) << (8 * sizeof(Bits) * i);
  return word;
}

// SWAR scan, several lanes per 64-bit word: y = (x & mask) ^ mask is zero exactly in lanes whose
// exponent is all ones. Every mask leaves the lane's top (sign) bit clear, so y + 0x7f..f sets that
// bit iff the lane is non-zero, without carrying into the next lane. Blocks are OR-reduced without
// branches (vectorizes); only a block with a hit is searched element by element.
template <typename Bits>
std::optional<size_t> scan_exponent_all_ones(std::span<const std::byte> bytes, Bits exponent_mask) {
  constexpr size_t kLanes = 8 / sizeof(Bits);
  constexpr uint64_t kTop = broadcast<Bits>(static_cast<Bits>(Bits{1} << (8 * sizeof(Bits) - 1)));
  const uint64_t mask = broadcast<Bits>(exponent_mask);
  const uint64_t below_top = kTop - broadcast<Bits>(1) ;  // 0x7f..f in every lane
  const size_t count = bytes.size() / sizeof(Bits);
  const size_t words = count / kLanes;
  constexpr size_t kBlockWords = 1024;
  auto element_is_bad = [&](size_t i) { return (load<Bits>(bytes.data() + i * sizeof(Bits)) & exponent_mask) == exponent_mask; };
  auto search = [&](size_t first, size_t last) -> std::optional<size_t> {
    for (size_t i = first; i < last; ++i) if (element_is_bad(i)) return i;
    return std::nullopt;
  };
  for (size_t w0 = 0; w0 < words; w0 += kBlockWords) {
    const size_t w1 = std::min(words, w0 + kBlockWords);
    uint64_t bad = 0;
    for (size_t w = w0; w < w1; ++w) {
      const uint64_t y = (load<uint64_t>(bytes.data() + 8 * w) & mask) ^ mask;
      bad |= ~(y + below_top) & kTop;
    }
    if (bad != 0) return search(w0 * kLanes, w1 * kLanes);
  }
  return search(words * kLanes, count);
}

}  // namespace

std::optional<DType> parse_dtype(std::string_view name) {
  for (size_t i = 0; i < static_cast<size_t>(DType::kCount); ++i) {
    if (kDTypeNames[i] == name) return static_cast<DType>(i);
  }
  return std::nullopt;
}

bool is_float_dtype(DType t) {
  switch (t) {
    case DType::kF16: case DType::kBF16: case DType::kF32: case DType::kF64:
    case DType::kF8E4M3: case DType::kF8E5M2:
      return true;
    default:
      return false;
  }
}

float f16_to_f32(uint16_t h) {
  const uint32_t sign = static_cast<uint32_t>(h & 0x8000u) << 16;
  const uint32_t exponent = (h >> 10) & 0x1fu;
  const uint32_t mantissa = h & 0x3ffu;
  if (exponent == 0x1f) return bits_to_f32(sign | 0x7f800000u | (mantissa << 13));
  if (exponent != 0) return bits_to_f32(sign | ((exponent + 112) << 23) | (mantissa << 13));
  // Zero or subnormal: mantissa * 2^-24 is exact in float32.
  const float magnitude = static_cast<float>(mantissa) * 0x1p-24f;
  return sign ? -magnitude : magnitude;
}

float bf16_to_f32(uint16_t bits) { return bits_to_f32(static_cast<uint32_t>(bits) << 16); }

float f8e4m3_to_f32(uint8_t b) {
  const bool negative = b & 0x80u;
  const uint32_t exponent = (b >> 3) & 0xfu;
  const uint32_t mantissa = b & 0x7u;
  float magnitude;
  if (exponent == 0xf && mantissa == 0x7) {
    magnitude = std::numeric_limits<float>::quiet_NaN();
  } else if (exponent == 0) {
    magnitude = static_cast<float>(mantissa) * 0x1p-9f;
  } else {
    magnitude = bits_to_f32(((exponent + 120) << 23) | (mantissa << 20));
  }
  return negative ? -magnitude : magnitude;
}

// E5M2 is the upper byte of an IEEE half.
float f8e5m2_to_f32(uint8_t b) { return f16_to_f32(static_cast<uint16_t>(b << 8)); }

uint16_t f32_to_bf16(float value) {
  const uint32_t bits = f32_to_bits(value);
  if ((bits & 0x7fffffffu) > 0x7f800000u) return static_cast<uint16_t>((bits >> 16) | 0x40u);
  const uint32_t rounding = 0x7fffu + ((bits >> 16) & 1u);
  return static_cast<uint16_t>((bits + rounding) >> 16);
}

uint16_t f32_to_f16(float value) {
  uint32_t x = f32_to_bits(value);
  const uint16_t sign = static_cast<uint16_t>((x >> 16) & 0x8000u);
  x &= 0x7fffffffu;
  if (x > 0x7f800000u) return sign | 0x7e00u;          // NaN
  if (x >= 0x477ff000u) return sign | 0x7c00u;         // >= 65520 rounds to infinity
  if (x >= 0x38800000u) {                              // normal half range, >= 2^-14
    x += 0xfffu + ((x >> 13) & 1u);                    // round to nearest even
    return static_cast<uint16_t>(sign | ((x - 0x38000000u) >> 13));
  }
  if (x <= 0x33000000u) return sign;                   // <= 2^-25 rounds to zero
  // Subnormal: scale to units of 2^-24 (exact) and round to nearest even.
  const float units = bits_to_f32(x) * 0x1p24f;
  return static_cast<uint16_t>(sign | static_cast<uint16_t>(std::nearbyint(units)));
}

void convert_to_f32(DType src_type, const std::byte* src, float* dst, size_t count) {
  switch (src_type) {
    case DType::kF32:
      std::memcpy(dst, src, count * sizeof(float));
      return;
    case DType::kBF16:
      for (size_t i = 0; i < count; ++i) dst[i] = bf16_to_f32(load<uint16_t>(src + 2 * i));
      return;
    case DType::kF16:
      for (size_t i = 0; i < count; ++i) dst[i] = f16_to_f32(load<uint16_t>(src + 2 * i));
      return;
    case DType::kF64:
      for (size_t i = 0; i < count; ++i) dst[i] = static_cast<float>(load<double>(src + 8 * i));
      return;
    case DType::kF8E4M3:
      for (size_t i = 0; i < count; ++i) dst[i] = f8e4m3_to_f32(load<uint8_t>(src + i));
      return;
    case DType::kF8E5M2:
      for (size_t i = 0; i < count; ++i) dst[i] = f8e5m2_to_f32(load<uint8_t>(src + i));
      return;
    default:
      throw std::logic_error("convert_to_f32: not a float dtype: " + std::string(dtype_name(src_type)));
  }
}

std::optional<size_t> find_non_finite(DType type, std::span<const std::byte> bytes) {
  switch (type) {
    case DType::kF32: return scan_exponent_all_ones<uint32_t>(bytes, 0x7f800000u);
    case DType::kF64:
      for (size_t i = 0; i < bytes.size() / 8; ++i) {
        if ((load<uint64_t>(bytes.data() + 8 * i) & 0x7ff0000000000000ull) == 0x7ff0000000000000ull) return i;
      }
      return std::nullopt;
    case DType::kF16: return scan_exponent_all_ones<uint16_t>(bytes, 0x7c00u);
    case DType::kBF16: return scan_exponent_all_ones<uint16_t>(bytes, 0x7f80u);
    case DType::kF8E5M2: return scan_exponent_all_ones<uint8_t>(bytes, 0x7cu);
    case DType::kF8E4M3: return scan_exponent_all_ones<uint8_t>(bytes, 0x7fu);  // only NaN exists
    default: return std::nullopt;
  }
}

}  // namespace loopvla
