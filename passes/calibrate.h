// Calibrated weight quantization (symmetric codes in [-max_code, max_code] with one scale per group
// of inputs: int4 group-wise, max_code 7; int8 per output row, group = inputs, max_code 127; the
// same encodings as round-to-nearest): codes and scales chosen to minimize the layer-output error
// ||X (W - Ŵ)^T||² on calibration activations X, rather than the weight error.
//
//  1. Clipping: each group's scale is picked from a grid of clip ratios (max|w| / max_code times 1.0 ..
//     0.75), by the output error the group's rounding would cause (diag(XᵀX)-weighted).
//  2. Rounding with error feedback (GPTQ, Frantar et al. 2022): columns are rounded in order and
//     each one's output error is compensated on the columns not yet rounded, through the Cholesky
//     factor of (XᵀX + λI)⁻¹.
//  3. Scales refit: with the codes fixed, the per-group scales that minimize ||X (W - Ŵ)^T||² —
//     a least-squares problem (one residual block of K residuals and one parameter block of K/g
//     scales per output row, whitened by the Cholesky factor of XᵀX) solved with Ceres, sparse
//     normal Cholesky (SuiteSparse).
#pragma once

#include <cstdint>
#include <vector>

namespace loopvla {

struct QuantCodes {
  std::vector<int8_t> q;      // [rows, cols], each in [-max_code, max_code]
  std::vector<float> scales;  // [rows, cols / group]
};

// w [rows, cols] row-major; x [samples, cols] the activations the layer multiplies w by.
QuantCodes calibrate_weight(const std::vector<float>& w, int64_t rows, int64_t cols, int64_t group, int max_code, const std::vector<float>& x,
                            int64_t samples);

// Round-to-nearest with max|w| / max_code scales, for weights without activations.
QuantCodes round_weight(const std::vector<float>& w, int64_t rows, int64_t cols, int64_t group, int max_code);

}  // namespace loopvla
