#include <cmath>
#include <cstring>
#include <numbers>
#include <stdexcept>

#include "runtime/kernels.h"

namespace loopvla::kernels {

void rope_inverse_frequencies(const RopeParams& p, double* inv) {
  const int64_t pairs = p.head_dim / 2;
  for (int64_t j = 0; j < pairs; ++j) {
    double f = 1.0 / std::pow(p.theta, static_cast<double>(2 * j) / static_cast<double>(p.head_dim));
    if (p.scaling == RopeParams::Scaling::kLinear) {
      f /= p.factor;
    } else if (p.scaling == RopeParams::Scaling::kLlama3) {
      // Llama 3: long wavelengths slowed by `factor`, short kept, a smooth blend between.
      const double wavelength = 2 * std::numbers::pi / f;
      const double low_wavelength = p.original_max_positions / p.low_freq_factor;
      const double high_wavelength = p.original_max_positions / p.high_freq_factor;
      if (wavelength > low_wavelength) {
        f /= p.factor;
      } else if (wavelength >= high_wavelength) {
        const double smooth = (p.original_max_positions / wavelength - p.low_freq_factor) / (p.high_freq_factor - p.low_freq_factor);
        f = (1 - smooth) * f / p.factor + smooth * f;
      }
    }
    inv[j] = f;
  }
}

namespace {

// Which position row (0 = t, 1 = h, 2 = w) drives rotary pair j.
int axis_of_pair(const RopeParams& p, int64_t j) {
  if (p.mrope_section.empty()) return 0;
  const auto& s = p.mrope_section;
  if (p.mrope_interleaved) {
    // Pairs cycle t, h, w; h and w take pairs 1, 4, 7, ... and 2, 5, 8, ... up to 3 * their size.
    if (j % 3 == 1 && j < 3 * s[1]) return 1;
    if (j % 3 == 2 && j < 3 * s[2]) return 2;
    return 0;
  }
  if (j < s[0]) return 0;
  if (j < s[0] + s[1]) return 1;
  return 2;
}

// The inverse frequencies on the stack: the rope kernels run inside allocation-free steps.
struct InverseFrequencies {
  explicit InverseFrequencies(const RopeParams& p) {
    if (p.head_dim / 2 > kMaxRopePairs) throw std::logic_error("rope: head_dim above 2 * kMaxRopePairs");
    rope_inverse_frequencies(p, values);
  }
  double values[kMaxRopePairs];
};

}  // namespace

void rope_tables(const RopeParams& p, const int64_t* positions, int64_t seq, float* cos_out, float* sin_out) {
  const InverseFrequencies inv(p);
  const int64_t pairs = p.head_dim / 2;
  for (int64_t t = 0; t < seq; ++t) {
    for (int64_t j = 0; j < pairs; ++j) {
      const int64_t pos = positions[axis_of_pair(p, j) * seq + t];
      const double angle = static_cast<double>(pos) * inv.values[j];
      cos_out[t * pairs + j] = static_cast<float>(std::cos(angle));
      sin_out[t * pairs + j] = static_cast<float>(std::sin(angle));
    }
  }
}

void rope_tables_lookup(const RopeParams& p, const int64_t* positions, int64_t seq, const float* cos_table, const float* sin_table,
                        int64_t table_rows, float* cos_out, float* sin_out) {
  const InverseFrequencies inv(p);
  const int64_t pairs = p.head_dim / 2;
  for (int64_t t = 0; t < seq; ++t) {
    for (int64_t j = 0; j < pairs; ++j) {
      const int64_t pos = positions[axis_of_pair(p, j) * seq + t];
      if (pos >= 0 && pos < table_rows) {
        cos_out[t * pairs + j] = cos_table[pos * pairs + j];
        sin_out[t * pairs + j] = sin_table[pos * pairs + j];
      } else {
        const double angle = static_cast<double>(pos) * inv.values[j];
        cos_out[t * pairs + j] = static_cast<float>(std::cos(angle));
        sin_out[t * pairs + j] = static_cast<float>(std::sin(angle));
      }
    }
  }
}

void rope(const RopeParams& p, const float* x, const int64_t* positions, int64_t seq, int64_t heads, const float* cos_table,
          const float* sin_table, int64_t table_rows, float* scratch, float* y) {
  const int64_t pairs = p.head_dim / 2;
  float* cos_t = scratch;
  float* sin_t = scratch + seq * pairs;
  if (cos_table != nullptr) {
    rope_tables_lookup(p, positions, seq, cos_table, sin_table, table_rows, cos_t, sin_t);
  } else {
    rope_tables(p, positions, seq, cos_t, sin_t);
  }
  std::memcpy(y, x, static_cast<size_t>(seq * heads * p.head_dim) * sizeof(float));
  rope_apply(y, seq, heads, p.head_dim, cos_t, sin_t);
}

void loop_index_encoding(int64_t iteration, int64_t dim, double base, float* out) {
  for (int64_t i = 0; i < dim / 2; ++i) {
    const double angle = static_cast<double>(iteration) / std::pow(base, static_cast<double>(2 * i) / static_cast<double>(dim));
    out[2 * i] = static_cast<float>(std::sin(angle));
    out[2 * i + 1] = static_cast<float>(std::cos(angle));
  }
}

void rope_apply(float* x, int64_t seq, int64_t heads, int64_t head_dim, const float* cos_t, const float* sin_t) {
  const int64_t half = head_dim / 2;
  for (int64_t t = 0; t < seq; ++t) {
    const float* c = cos_t + t * half;
    const float* s = sin_t + t * half;
    for (int64_t h = 0; h < heads; ++h) {
      float* v = x + (t * heads + h) * head_dim;
      for (int64_t j = 0; j < half; ++j) {
        const float a = v[j], b = v[j + half];
        v[j] = a * c[j] - b * s[j];
        v[j + half] = b * c[j] + a * s[j];
      }
    }
  }
}

}  // namespace loopvla::kernels
