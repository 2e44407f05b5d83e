// The one helper passes use to create constants.
#pragma once

#include <memory>
#include <span>
#include <string>
#include <vector>

#include "graph/ir.h"

namespace loopvla {

// Registers a weight whose bytes `owner` keeps alive and returns its weight node, placed first in
// the top block (a leaf is valid before any user). An existing weight of that name is reused.
ValueId add_constant(Graph& graph, const std::string& name, DType dtype, std::vector<int64_t> shape,
                     std::span<const std::byte> bytes, std::shared_ptr<const void> owner);

template <typename T>
ValueId add_constant(Graph& graph, const std::string& name, DType dtype, std::vector<int64_t> shape, std::shared_ptr<std::vector<T>> data) {
  const auto bytes = std::as_bytes(std::span<const T>(*data));
  return add_constant(graph, name, dtype, std::move(shape), bytes, std::move(data));
}

}  // namespace loopvla
