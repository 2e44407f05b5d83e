#include <algorithm>
#include <cmath>

#include "runtime/vision_kernels.h"

namespace loopvla::kernels {
namespace {

// torch.linspace(0, side - 1, n) evaluated in double (transformers uses f32: the difference is
// below 1e-6 of a grid cell).
double grid_point(int64_t i, int64_t n, int64_t side) {
  return n == 1 ? 0.0 : static_cast<double>(i) * static_cast<double>(side - 1) / static_cast<double>(n - 1);
}

}  // namespace

std::vector<PatchCoord> vision_patch_coords(std::span<const int64_t> grids, int64_t merge) {
  std::vector<PatchCoord> coords;
  for (size_t g = 0; g + 2 < grids.size(); g += 3) {
    const int64_t t = grids[g], h = grids[g + 1], w = grids[g + 2];
    for (int64_t frame = 0; frame < t; ++frame) {
      for (int64_t br = 0; br < h / merge; ++br) {
        for (int64_t bc = 0; bc < w / merge; ++bc) {
          for (int64_t ir = 0; ir < merge; ++ir) {
            for (int64_t ic = 0; ic < merge; ++ic) coords.push_back({br * merge + ir, bc * merge + ic});
          }
        }
      }
    }
  }
  return coords;
}

std::vector<int64_t> vision_frame_lengths(std::span<const int64_t> grids) {
  std::vector<int64_t> lengths;
  for (size_t g = 0; g + 2 < grids.size(); g += 3) {
    for (int64_t frame = 0; frame < grids[g]; ++frame) lengths.push_back(grids[g + 1] * grids[g + 2]);
  }
  return lengths;
}

void vision_pos_embed(const float* table, int64_t side, int64_t dim, std::span<const int64_t> grids, int64_t merge, float* out) {
  int64_t patch = 0;
  for (size_t g = 0; g + 2 < grids.size(); g += 3) {
    const int64_t h = grids[g + 1], w = grids[g + 2];
    const std::vector<PatchCoord> coords = vision_patch_coords(grids.subspan(g, 3), merge);
    for (const PatchCoord& c : coords) {
      const double y = grid_point(c.row, h, side), x = grid_point(c.col, w, side);
      const auto y0 = static_cast<int64_t>(y), x0 = static_cast<int64_t>(x);  // truncation, as .int()
      const int64_t y1 = std::min(y0 + 1, side - 1), x1 = std::min(x0 + 1, side - 1);
      const double dy = y - static_cast<double>(y0), dx = x - static_cast<double>(x0);
      const float* corner[4] = {table + (y0 * side + x0) * dim, table + (y0 * side + x1) * dim, table + (y1 * side + x0) * dim,
                                table + (y1 * side + x1) * dim};
      const float weight[4] = {static_cast<float>((1 - dy) * (1 - dx)), static_cast<float>((1 - dy) * dx), static_cast<float>(dy * (1 - dx)),
                               static_cast<float>(dy * dx)};
      float* row = out + patch * dim;
      for (int64_t d = 0; d < dim; ++d) {
        row[d] = corner[0][d] * weight[0] + corner[1][d] * weight[1] + corner[2][d] * weight[2] + corner[3][d] * weight[3];
      }
      ++patch;
    }
  }
}

void vision_rope_tables(int64_t head_dim, std::span<const int64_t> grids, int64_t merge, double theta, float* cos, float* sin) {
  const int64_t half = head_dim / 2, quarter = head_dim / 4;
  std::vector<float> inv(static_cast<size_t>(quarter));
  for (int64_t i = 0; i < quarter; ++i) {
    inv[static_cast<size_t>(i)] = static_cast<float>(1.0 / std::pow(theta, static_cast<double>(2 * i) / static_cast<double>(half)));
  }
  const std::vector<PatchCoord> coords = vision_patch_coords(grids, merge);
  for (size_t p = 0; p < coords.size(); ++p) {
    for (int64_t i = 0; i < half; ++i) {
      const int64_t pos = i < quarter ? coords[p].row : coords[p].col;
      const float angle = static_cast<float>(pos) * inv[static_cast<size_t>(i % quarter)];
      cos[static_cast<int64_t>(p) * half + i] = static_cast<float>(std::cos(static_cast<double>(angle)));
      sin[static_cast<int64_t>(p) * half + i] = static_cast<float>(std::sin(static_cast<double>(angle)));
    }
  }
}

void vision_rope_apply(const float* x, int64_t patches, int64_t heads, int64_t head_dim, const float* cos, const float* sin, float* out) {
  const int64_t half = head_dim / 2;
  for (int64_t p = 0; p < patches; ++p) {
    const float* c = cos + p * half;
    const float* s = sin + p * half;
    for (int64_t hd = 0; hd < heads; ++hd) {
      const float* a = x + (p * heads + hd) * head_dim;
      float* y = out + (p * heads + hd) * head_dim;
      for (int64_t i = 0; i < half; ++i) {
        y[i] = a[i] * c[i] - a[i + half] * s[i];
        y[i + half] = a[i + half] * c[i] + a[i] * s[i];
      }
    }
  }
}

}  // namespace loopvla::kernels
