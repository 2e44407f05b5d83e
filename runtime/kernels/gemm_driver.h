// The blocked GEMM loop nest the f32, bf16 and int8 GEMMs share (gemm_*.inc): a thread takes a
// contiguous range of column tiles (a few panels of kLinearPanel outputs); per column tile, k
// blocks outer (the tile's weights for one block stay in L2) and row tiles inner (the register
// tile). `first` / `last` tell the register tile whether to start from zero and whether to finish
// (bias, rescale): between k blocks the partial sums are stored to y and reloaded (exact).
#pragma once

#include <algorithm>
#include <cstdint>

#include "runtime/kernels.h"

// An unnamed namespace: included by every ISA's translation unit, each keeping its own copy.
namespace loopvla::kernels::gemm {
namespace {

struct ColumnTile {
  int64_t panel = 0;   // its first panel
  int64_t col = 0;     // its first output column
  int panels = 0;      // panels it has (the last tile may have fewer)
  int64_t width = 0;   // output columns it has (the last panel may be partial)
};

inline int64_t panel_count(int64_t out) { return (out + kLinearPanel - 1) / kLinearPanel; }
inline int64_t column_tile_count(int64_t out, int tile_panels) { return (panel_count(out) + tile_panels - 1) / tile_panels; }

inline ColumnTile column_tile_at(int64_t ct, int tile_panels, int64_t out) {
  ColumnTile t;
  t.panel = ct * tile_panels;
  t.col = t.panel * kLinearPanel;
  t.panels = static_cast<int>(std::min<int64_t>(tile_panels, panel_count(out) - t.panel));
  t.width = std::min<int64_t>(t.panels * kLinearPanel, out - t.col);
  return t;
}

// tile(k0, kc, first, last, row_tile) for k blocks [k0, k0 + kc) of `k_total` outer, row tiles inner.
template <class Tile>
void for_each_block(int64_t k_total, int64_t k_block, int64_t row_tiles, const Tile& tile) {
  for (int64_t k0 = 0; k0 < k_total; k0 += k_block) {
    const int64_t kc = std::min(k_block, k_total - k0);
    for (int64_t t = 0; t < row_tiles; ++t) tile(k0, kc, k0 == 0, k0 + kc == k_total, t);
  }
}

// Below this many multiply-adds a call runs on the caller's thread: waking workers costs more.
constexpr int64_t kMinThreadedWork = int64_t{1} << 20;

inline ThreadPool* pool_for(const ExecContext& c, int64_t rows, int64_t in, int64_t out) {
  return rows * in * out >= kMinThreadedWork ? c.pool : nullptr;
}

}  // namespace
}  // namespace loopvla::kernels::gemm
