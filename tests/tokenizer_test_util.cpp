#include "tests/tokenizer_test_util.h"

#include <fstream>
#include <sstream>
#include <stdexcept>

#include "runtime/tokenizer/json_scan.h"
#include "tests/test_util.h"

namespace loopvla::test {

std::string qwen3_tokenizer_dir() { return data_path("tokenizer-qwen3"); }

const tokenizer::Tokenizer& qwen3_tokenizer() {
  static const tokenizer::Tokenizer t = tokenizer::Tokenizer::load(qwen3_tokenizer_dir());
  return t;
}

std::string qwen3_json_with_string_merges() {
  std::ifstream in(qwen3_tokenizer_dir() + "/tokenizer.json", std::ios::binary);
  std::stringstream bytes;
  bytes << in.rdbuf();
  const std::string json = bytes.str();
  // Re-emit model.merges only; everything else stays byte for byte.
  const size_t key = json.find("\"merges\"");
  if (key == std::string::npos) throw std::runtime_error("fixture has no merges");
  const size_t open = json.find('[', key);
  tokenizer::JsonScanner scan(std::string_view(json).substr(open), "fixture");
  std::string merges = "[";
  scan.expect('[');
  bool first = true;
  do {
    scan.expect('[');
    const std::string left(scan.read_string());
    scan.expect(',');
    const std::string right(scan.read_string());
    scan.expect(']');
    merges += (first ? "" : ",") + nlohmann::json(left + " " + right).dump();
    first = false;
  } while (scan.next_item(']'));
  merges += "]";
  return json.substr(0, open) + merges + json.substr(open + scan.offset());
}

const tokenizer::Tokenizer& qwen3_tokenizer_string_merges() {
  static const tokenizer::Tokenizer t =
      tokenizer::Tokenizer::from_json(qwen3_json_with_string_merges(), "tokenizer.json (string merges)");
  return t;
}

std::vector<nlohmann::json> tokenizer_cases(const std::string& file) {
  std::ifstream in(qwen3_tokenizer_dir() + "/" + file);
  if (!in) throw std::runtime_error("cannot open " + file);
  std::vector<nlohmann::json> cases;
  for (std::string line; std::getline(in, line);) {
    if (!line.empty()) cases.push_back(nlohmann::json::parse(line));
  }
  return cases;
}

}  // namespace loopvla::test
