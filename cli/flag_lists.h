// Comma-separated flag values ("1,2,3", "logits,hidden_states"), parsed with errors naming the flag.
#pragma once

#include <cstdint>
#include <string>
#include <vector>

namespace loopvla::cli {

std::vector<std::string> split_list(const std::string& text);
std::vector<int64_t> parse_int_list(const std::string& text, const std::string& flag);

}  // namespace loopvla::cli
