// Data movement, index and weight-decoding kernels: the placement ops of LoopVLA (tokens into the
// sequence, heads reading rows back), the fused MLP's split, and the quantized-weight decoders. One
// implementation each, shared by the interpreter and generated runtimes.
#include <algorithm>
#include <cstring>

#include "runtime/kernels.h"

namespace loopvla::kernels {

void add_repeated(const float* a, int64_t a_count, const float* b, int64_t b_count, float* y) {
  for (int64_t start = 0; start < a_count; start += b_count) add(a + start, b, y + start, b_count);
}

void mean_rows(const float* x, int64_t rows, int64_t dim, float* y) {
  for (int64_t c = 0; c < dim; ++c) {
    double sum = 0;
    for (int64_t r = 0; r < rows; ++r) sum += x[r * dim + c];
    y[c] = static_cast<float>(sum / static_cast<double>(rows));
  }
}

void gather_rows(const float* src, int64_t width, const int64_t* rows, int64_t count, float* y) {
  for (int64_t r = 0; r < count; ++r) std::memcpy(y + r * width, src + rows[r] * width, static_cast<size_t>(width) * sizeof(float));
}

bool scatter_rows(const float* base, int64_t seq, int64_t width, const float* values, const int64_t* rows, int64_t count, float* y) {
  if (y != base) std::memcpy(y, base, static_cast<size_t>(seq * width) * sizeof(float));
  for (int64_t r = 0; r < count; ++r) {
    if (rows[r] < 0 || rows[r] >= seq) return false;
    std::memcpy(y + rows[r] * width, values + r * width, static_cast<size_t>(width) * sizeof(float));
  }
  return true;
}

void slice_cols(const float* src, int64_t rows, int64_t width, int64_t start, int64_t count, float* y) {
  for (int64_t r = 0; r < rows; ++r) std::memcpy(y + r * count, src + r * width + start, static_cast<size_t>(count) * sizeof(float));
}

int64_t token_positions(const int64_t* ids, int64_t seq, const int64_t* wanted, int64_t wanted_count, int64_t* out, int64_t capacity) {
  int64_t found = 0;
  for (int64_t i = 0; i < seq; ++i) {
    if (std::find(wanted, wanted + wanted_count, ids[i]) == wanted + wanted_count) continue;
    if (found < capacity) out[found] = i;
    ++found;
  }
  return found;
}

int64_t last_token_positions(const int64_t* ids, int64_t seq, const int64_t* wanted, int64_t wanted_count, int64_t* out, int64_t count) {
  const int64_t found = token_positions(ids, seq, wanted, wanted_count, out, 0);
  if (found < count) return found;
  int64_t slot = count;
  for (int64_t i = seq - 1; i >= 0 && slot > 0; --i) {
    if (std::find(wanted, wanted + wanted_count, ids[i]) != wanted + wanted_count) out[--slot] = i;
  }
  return found;
}

void token_types(const int64_t* ids, int64_t seq, const int64_t* action_ids, int64_t action_count, const int64_t* sufficiency_ids,
                 int64_t sufficiency_count, int64_t* out) {
  for (int64_t i = 0; i < seq; ++i) {
    out[i] = kContextToken;
    if (std::find(action_ids, action_ids + action_count, ids[i]) != action_ids + action_count) out[i] = kActionToken;
    if (std::find(sufficiency_ids, sufficiency_ids + sufficiency_count, ids[i]) != sufficiency_ids + sufficiency_count) {
      out[i] = kSufficiencyToken;
    }
  }
}

bool ids_in_range(const int64_t* ids, int64_t count, int64_t vocab, int64_t* bad) {
  for (int64_t i = 0; i < count; ++i) {
    if (ids[i] < 0 || ids[i] >= vocab) {
      *bad = i;
      return false;
    }
  }
  return true;
}

void gate_up_swiglu(Mode mode, const float* x, int64_t rows, int64_t in, const LinearWeights& w, int64_t f, const float* bias, float* scratch,
                    float* y) {
  for (int64_t first = 0; first < rows; first += kSwigluRowBlock) {
    const int64_t block = std::min(kSwigluRowBlock, rows - first);
    linear(mode, x + first * in, block, in, w, 2 * f, bias, scratch);
    for (int64_t r = 0; r < block; ++r) {
      float* gate = scratch + r * 2 * f;
      silu(gate, gate, f);
      mul(gate, gate + f, y + (first + r) * f, f);
    }
  }
}

void gate_up_swiglu(Mode mode, const float* x, int64_t rows, int64_t in, const LinearWeights& w, int64_t f, const float* bias, float* y,
                    const ExecContext& context) {
  const int64_t block_rows = std::min(kSwigluContextRows, rows);
  float* const gate_up = context.scratch;
  const ExecContext rest = context.after(block_rows * 2 * f);
  for (int64_t first = 0; first < rows; first += block_rows) {
    const int64_t block = std::min(block_rows, rows - first);
    linear(mode, x + first * in, block, in, w, 2 * f, bias, gate_up, rest);
    ThreadPool* pool = block * f >= (int64_t{1} << 14) ? context.pool : nullptr;
    parallel_for(pool, block, [&](int64_t begin, int64_t end, int) {
      for (int64_t r = begin; r < end; ++r) {
        float* gate = gate_up + r * 2 * f;
        silu(gate, gate, f);
        mul(gate, gate + f, y + (first + r) * f, f);
      }
    });
  }
}

void dequantize_int8(const uint8_t* payload, const float* scale, int64_t rows, int64_t cols, float* w) {
  for (int64_t i = 0; i < rows * cols; ++i) w[i] = static_cast<float>(static_cast<int8_t>(payload[i])) * scale[i / cols];
}

void dequantize_int4(const uint8_t* payload, const float* scale, int64_t rows, int64_t cols, int64_t group, float* w) {
  for (int64_t r = 0; r < rows; ++r) {
    for (int64_t c = 0; c < cols; ++c) {
      const uint8_t byte = payload[(r * cols + c) / 2];
      const int nibble = (c % 2 == 0) ? (byte & 0xf) : (byte >> 4);
      w[r * cols + c] = static_cast<float>(nibble >= 8 ? nibble - 16 : nibble) * scale[r * (cols / group) + c / group];
    }
  }
}

}  // namespace loopvla::kernels
