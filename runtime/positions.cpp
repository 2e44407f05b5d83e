#include "runtime/positions.h"

#include <algorithm>
#include <string>

#include "runtime/error.h"

namespace loopvla {

std::vector<int64_t> sequential_positions(int64_t seq) {
  std::vector<int64_t> p(static_cast<size_t>(seq));
  for (int64_t i = 0; i < seq; ++i) p[static_cast<size_t>(i)] = i;
  return p;
}

std::vector<int64_t> mrope_positions(std::span<const int64_t> ids, int64_t image_token_id, std::span<const ImageGrid> grids,
                                     int64_t spatial_merge) {
  const size_t seq = ids.size();
  std::vector<int64_t> pos(3 * seq);
  auto set = [&](size_t token, int64_t t, int64_t h, int64_t w) {
    pos[token] = t;
    pos[seq + token] = h;
    pos[2 * seq + token] = w;
  };
  int64_t next = 0;  // the position the next text token takes
  size_t image = 0;
  size_t i = 0;
  while (i < seq) {
    if (ids[i] != image_token_id) {
      set(i, next, next, next);
      ++next;
      ++i;
      continue;
    }
    size_t run = 0;
    while (i + run < seq && ids[i + run] == image_token_id) ++run;
    if (image >= grids.size()) throw InputError("input_ids hold more image placeholder runs than image_grid_thw has rows (" + std::to_string(grids.size()) + ")");
    const ImageGrid& g = grids[image];
    if (g.t < 1 || g.h < 1 || g.w < 1 || g.h % spatial_merge != 0 || g.w % spatial_merge != 0) {
      throw InputError("image_grid_thw row " + std::to_string(image) + " must be positive with h and w divisible by the spatial merge " + std::to_string(spatial_merge));
    }
    const int64_t gh = g.h / spatial_merge, gw = g.w / spatial_merge;
    if (static_cast<int64_t>(run) != g.t * gh * gw) {
      throw InputError("image " + std::to_string(image) + " has " + std::to_string(run) + " placeholder tokens but its grid needs " + std::to_string(g.t * gh * gw));
    }
    int64_t largest = next;
    for (int64_t ti = 0; ti < g.t; ++ti) {
      for (int64_t hi = 0; hi < gh; ++hi) {
        for (int64_t wi = 0; wi < gw; ++wi) {
          set(i++, next + ti, next + hi, next + wi);
          largest = std::max({largest, next + ti, next + hi, next + wi});
        }
      }
    }
    next = largest + 1;
    ++image;
  }
  if (image != grids.size()) throw InputError("image_grid_thw has " + std::to_string(grids.size()) + " rows but input_ids hold " + std::to_string(image) + " image placeholder runs");
  return pos;
}

std::vector<ImageGrid> image_grids_of(const std::map<std::string, HostTensor>& inputs) {
  std::vector<ImageGrid> grids;
  const auto g = inputs.find("image_grid_thw");
  if (g == inputs.end()) return grids;
  if (g->second.dtype != DType::kI64 || g->second.shape.size() != 2 || g->second.shape[1] != 3) {
    throw InputError("input 'image_grid_thw' must be an integer tensor [images, 3]");
  }
  for (int64_t r = 0; r < g->second.shape[0]; ++r) {
    const int64_t* row = g->second.i64.data() + 3 * r;
    grids.push_back({row[0], row[1], row[2]});
  }
  return grids;
}

HostTensor position_ids_for(const std::map<std::string, HostTensor>& inputs, int64_t rank, int64_t image_token_id, int64_t spatial_merge) {
  const auto ids = inputs.find("input_ids");
  if (ids == inputs.end() || ids->second.dtype != DType::kI64 || ids->second.shape.size() != 1) {
    throw InputError("input 'input_ids' must be given as a 1-D integer tensor");
  }
  const int64_t seq = ids->second.shape[0];
  if (rank == 1) return HostTensor::ints({seq}, sequential_positions(seq));
  return HostTensor::ints({3, seq}, mrope_positions(ids->second.i64, image_token_id, image_grids_of(inputs), spatial_merge));
}

}  // namespace loopvla
