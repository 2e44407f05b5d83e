// The Qwen3 tokenizer fixture (tests/data/tokenizer-qwen3), loaded once per test program, in both
// merge spellings.
#pragma once

#include <string>
#include <vector>

#include <nlohmann/json.hpp>

#include "runtime/tokenizer/tokenizer.h"

namespace loopvla::test {

std::string qwen3_tokenizer_dir();
const tokenizer::Tokenizer& qwen3_tokenizer();
// The same tokenizer.json with its merges rewritten as "a b" strings (Qwen2.5 / Qwen3-VL layout).
const tokenizer::Tokenizer& qwen3_tokenizer_string_merges();
std::string qwen3_json_with_string_merges();
// The lines of a .jsonl file under tests/data/tokenizer-qwen3.
std::vector<nlohmann::json> tokenizer_cases(const std::string& file);

}  // namespace loopvla::test
