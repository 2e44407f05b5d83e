#include <gtest/gtest.h>

#include "runtime/error.h"
#include "runtime/positions.h"

namespace loopvla {
namespace {

TEST(Positions, TextOnlyIsSequentialOnAllAxes) {
  const std::vector<int64_t> ids = {5, 6, 7};
  const auto p = mrope_positions(ids, 99, {}, 2);
  EXPECT_EQ(p, (std::vector<int64_t>{0, 1, 2, 0, 1, 2, 0, 1, 2}));
}

TEST(Positions, ImageTokensSitOnTheirMergedGrid) {
  // text(2) image(t=1, 4x6 patches -> 2x3 merged = 6 tokens) text(2)
  const int64_t I = 9;
  const std::vector<int64_t> ids = {1, 2, I, I, I, I, I, I, 3, 4};
  const ImageGrid grid{1, 4, 6};
  const auto p = mrope_positions(ids, I, std::span(&grid, 1), 2);
  const size_t s = ids.size();
  const std::vector<int64_t> t(p.begin(), p.begin() + static_cast<long>(s));
  const std::vector<int64_t> h(p.begin() + static_cast<long>(s), p.begin() + static_cast<long>(2 * s));
  const std::vector<int64_t> w(p.begin() + static_cast<long>(2 * s), p.end());
  // Image starts at 2: t stays 2; h = 2 + row; w = 2 + column. Next text = 1 + max(2 + 2) = 5.
  EXPECT_EQ(t, (std::vector<int64_t>{0, 1, 2, 2, 2, 2, 2, 2, 5, 6}));
  EXPECT_EQ(h, (std::vector<int64_t>{0, 1, 2, 2, 2, 3, 3, 3, 5, 6}));
  EXPECT_EQ(w, (std::vector<int64_t>{0, 1, 2, 3, 4, 2, 3, 4, 5, 6}));
}

TEST(Positions, PlaceholderCountMustMatchTheGrid) {
  const std::vector<int64_t> ids = {1, 9, 9, 9};
  const ImageGrid grid{1, 4, 4};
  EXPECT_THROW(mrope_positions(ids, 9, std::span(&grid, 1), 2), InputError);
  EXPECT_THROW(mrope_positions(ids, 9, {}, 2), InputError);
}

}  // namespace
}  // namespace loopvla
