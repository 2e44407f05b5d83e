// Element types as safetensors names them, their sizes, and conversions to float32.
// Kernels, the importer and the IR share this one table.
#pragma once

#include <cstddef>
#include <cstdint>
#include <optional>
#include <span>
#include <string_view>

namespace loopvla {

enum class DType : uint8_t {
  kBool, kU8, kI8, kU16, kI16, kU32, kI32, kU64, kI64,
  kF16, kBF16, kF32, kF64, kF8E4M3, kF8E5M2,
  kCount
};

// Safetensors spelling of each dtype, indexed by the enum.
inline constexpr std::string_view kDTypeNames[] = {
    "BOOL", "U8",  "I8",  "U16", "I16", "U32",     "I32",    "U64",
    "I64",  "F16", "BF16", "F32", "F64", "F8_E4M3", "F8_E5M2"};
static_assert(std::size(kDTypeNames) == static_cast<size_t>(DType::kCount),
              "kDTypeNames must list every DType");

inline constexpr uint8_t kDTypeSizes[] = {1, 1, 1, 2, 2, 4, 4, 8, 8, 2, 2, 4, 8, 1, 1};
static_assert(std::size(kDTypeSizes) == static_cast<size_t>(DType::kCount),
              "kDTypeSizes must list every DType");

constexpr std::string_view dtype_name(DType t) { return kDTypeNames[static_cast<size_t>(t)]; }
constexpr size_t dtype_size(DType t) { return kDTypeSizes[static_cast<size_t>(t)]; }
std::optional<DType> parse_dtype(std::string_view name);
bool is_float_dtype(DType t);

// Scalar conversions; exact for every bit pattern (NaN stays NaN, infinities and subnormals kept).
float f16_to_f32(uint16_t bits);
float bf16_to_f32(uint16_t bits);
float f8e4m3_to_f32(uint8_t bits);  // E4M3FN: bias 7, no infinities, S.1111.111 is NaN
float f8e5m2_to_f32(uint8_t bits);  // IEEE-style: bias 15, infinities and NaNs
uint16_t f32_to_bf16(float value);  // round to nearest even; NaN stays a quiet NaN
uint16_t f32_to_f16(float value);   // round to nearest even; overflow goes to infinity

// Converts `count` elements of a float dtype starting at `src` (unaligned is fine) into `dst`.
void convert_to_f32(DType src_type, const std::byte* src, float* dst, size_t count);

// True when every element of a float tensor is finite. Works on raw bits, no conversion.
// Returns the index of the first non-finite element, or nullopt.
std::optional<size_t> find_non_finite(DType type, std::span<const std::byte> bytes);

}  // namespace loopvla
