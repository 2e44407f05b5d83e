// Reading tokenizer.json into a Tokenizer. Only the configurations Hugging Face `tokenizers`
// would run exactly as tokenizer.cpp does are accepted; anything else is a named error rather
// than a silently different encoding.
#include <fstream>

#include <nlohmann/json.hpp>

#include "runtime/error.h"
#include "runtime/tokenizer/json_scan.h"
#include "runtime/tokenizer/tokenizer.h"

namespace loopvla::tokenizer {

// The ids of the largest real vocabularies are near 262,000; a larger id is a broken file and
// would only make the id table huge.
constexpr int64_t kMaxTokenId = 1 << 24;

// GPT-2's split, which a ByteLevel pre-tokenizer with use_regex applies.
constexpr std::string_view kGpt2Pattern =
    R"('s|'t|'re|'ve|'m|'ll|'d| ?\p{L}+| ?\p{N}+| ?[^\s\p{L}\p{N}]+|\s+(?!\S)|\s+)";

class TokenizerLoader {
 public:
  TokenizerLoader(std::string_view json, std::string origin) : scan_(json, origin), origin_(std::move(origin)) {}

  Tokenizer load() {
    read_top_level();
    if (!have_model_) fail("has no \"model\"");
    if (!have_vocab_) fail("model has no vocab");
    ensure_bpe();
    for (size_t i = 0; i < early_merges_.size(); ++i) {
      bpe_->add_merge(early_merges_[i].first, early_merges_[i].second, i, origin_);
    }
    early_merges_ = {};
    bpe_->set_ignore_merges(ignore_merges_);
    Tokenizer t(std::move(*bpe_), read_pre_tokenizer());
    t.nfc_ = read_normalizer();
    check_decoder_and_post_processor();
    fill_ids(t);
    return t;
  }

 private:
  [[noreturn]] void fail(const std::string& what) const { throw InputError(origin_ + ": " + what); }

  void read_top_level() {
    scan_.set_context("the top-level object");
    if (!scan_.begin('{', '}')) fail("is an empty JSON object");
    do {
      const std::string key(scan_.read_string());
      scan_.expect(':');
      if (key == "model") {
        read_model();
      } else {
        scan_.set_context(key);
        sections_[key] = parse_small(scan_.skip_value(), key);
      }
      scan_.set_context("the top-level object");
    } while (scan_.next_item('}'));
    if (!scan_.at_end()) scan_.fail("trailing characters after the JSON object");
  }

  nlohmann::json parse_small(std::string_view raw, const std::string& where) const {
    try {
      return nlohmann::json::parse(raw);
    } catch (const nlohmann::json::exception& e) {
      fail(where + " is not valid JSON (" + e.what() + ")");
    }
  }

  void read_model() {
    have_model_ = true;
    scan_.set_context("model");
    if (!scan_.begin('{', '}')) fail("model is empty");
    do {
      const std::string key(scan_.read_string());
      scan_.expect(':');
      if (key == "vocab") {
        read_vocab();
      } else if (key == "merges") {
        read_merges();
      } else {
        scan_.set_context("model." + key);
        model_[key] = parse_small(scan_.skip_value(), "model." + key);
      }
      scan_.set_context("model");
    } while (scan_.next_item('}'));
    check_model_options();
  }

  void read_vocab() {
    scan_.set_context("model.vocab");
    if (have_vocab_) scan_.fail("model.vocab appears twice");
    have_vocab_ = true;
    vocab_.reserve(160000);
    if (!scan_.begin('{', '}')) return;
    do {
      token_.assign(scan_.read_string());
      scan_.expect(':');
      const int64_t id = scan_.read_integer();
      if (id < 0 || id >= kMaxTokenId) {
        scan_.fail("token '" + token_ + "' has id " + std::to_string(id) + ", outside 0.." +
                   std::to_string(kMaxTokenId - 1));
      }
      if (!vocab_.insert(token_, static_cast<int32_t>(id))) scan_.fail("token '" + token_ + "' appears twice");
    } while (scan_.next_item('}'));
  }

  // The model, once the vocabulary is read: merges after it are resolved as they are read.
  void ensure_bpe() {
    if (!bpe_) bpe_.emplace(std::move(vocab_), origin_);
  }

  void add_merge(std::string_view left, std::string_view right) {
    if (have_vocab_) {
      ensure_bpe();
      bpe_->add_merge(left, right, merge_count_, origin_);
    } else {  // merges before the vocabulary (legal JSON, never seen in practice): kept for later
      early_merges_.emplace_back(left, right);
    }
    ++merge_count_;
  }

  // Either spelling: ["a", "b"] pairs (tokenizers >= 0.20) or "a b" strings (older files, such as
  // Qwen2.5's and Qwen3-VL's). No byte-level token contains a space, so the one space splits exactly.
  void read_merges() {
    scan_.set_context("model.merges");
    if (merge_count_ > 0) scan_.fail("model.merges appears twice");
    if (!scan_.begin('[', ']')) return;
    do {
      if (scan_.peek() == '"') {
        const std::string_view merge = scan_.read_string();
        const size_t space = merge.find(' ');
        if (space == std::string_view::npos || merge.find(' ', space + 1) != std::string_view::npos ||
            space == 0 || space + 1 == merge.size()) {
          scan_.fail("merge " + std::to_string(merge_count_) + " '" + std::string(merge) +
                     "' is not two tokens separated by one space");
        }
        add_merge(merge.substr(0, space), merge.substr(space + 1));
      } else {
        const std::string which = "merge " + std::to_string(merge_count_);
        if (!scan_.begin('[', ']')) scan_.fail(which + " is an empty array");
        token_.assign(scan_.read_string());  // the next read may reuse the scanner's buffer
        if (!scan_.next_item(']')) scan_.fail(which + " has one token, not two");
        const std::string_view right = scan_.read_string();
        if (scan_.next_item(']')) scan_.fail(which + " has more than two tokens");
        add_merge(token_, right);
      }
    } while (scan_.next_item(']'));
  }

  // Options of a BPE model that change its output and are not implemented are refused.
  void check_model_options() {
    const auto type = model_.find("type");
    if (type != model_.end() && *type != "BPE") fail("unsupported model type " + type->dump() + " (only BPE)");
    auto unset = [&](const char* key) {
      const auto it = model_.find(key);
      return it == model_.end() || it->is_null() || *it == false || *it == "" ||
             (it->is_number() && it->get<double>() == 0.0);
    };
    for (const char* key : {"dropout", "continuing_subword_prefix", "end_of_word_suffix", "byte_fallback", "unk_token"}) {
      if (!unset(key)) fail("model." + std::string(key) + " = " + model_[key].dump() + " is not supported");
    }
    const auto ignore = model_.find("ignore_merges");
    ignore_merges_ = ignore != model_.end() && ignore->is_boolean() && ignore->get<bool>();
  }

  const nlohmann::json* section(const char* key) const {
    const auto it = sections_.find(key);
    return it == sections_.end() || it->second.is_null() ? nullptr : &it->second;
  }

  static std::string type_of(const nlohmann::json& j) {
    const auto t = j.find("type");
    return t != j.end() && t->is_string() ? t->get<std::string>() : "";
  }

  bool read_normalizer() const {
    const nlohmann::json* n = section("normalizer");
    if (n == nullptr) return false;
    if (type_of(*n) == "NFC") return true;
    fail("normalizer " + n->dump() + " is not supported (only NFC or none)");
  }

  void check_byte_level(const nlohmann::json& j, const char* where) const {
    if (j.value("add_prefix_space", false)) fail(std::string(where) + " ByteLevel add_prefix_space=true is not supported");
  }

  std::optional<SplitRegex> read_pre_tokenizer() const {
    const nlohmann::json* p = section("pre_tokenizer");
    if (p == nullptr) fail("has no pre_tokenizer (a byte-level BPE needs ByteLevel)");
    std::vector<nlohmann::json> steps;
    if (type_of(*p) == "Sequence" && p->contains("pretokenizers") && (*p)["pretokenizers"].is_array()) {
      steps.assign((*p)["pretokenizers"].begin(), (*p)["pretokenizers"].end());
    } else {
      steps.push_back(*p);
    }
    // Accepted shapes: [Split(regex, Isolated), ByteLevel(use_regex=false)] or [ByteLevel(use_regex=true)].
    std::optional<SplitRegex> split;
    bool byte_level = false;
    for (const auto& step : steps) {
      const std::string type = type_of(step);
      if (type == "Split" && !split && !byte_level) {
        const auto& pattern = step.value("pattern", nlohmann::json::object());
        if (!pattern.contains("Regex") || !pattern["Regex"].is_string()) {
          fail("pre_tokenizer Split without a {\"Regex\": ...} pattern is not supported");
        }
        if (step.value("behavior", "") != "Isolated" || step.value("invert", false)) {
          fail("pre_tokenizer Split must have behavior Isolated and invert false");
        }
        split.emplace(pattern["Regex"].get<std::string>(), origin_);
      } else if (type == "ByteLevel" && !byte_level) {
        check_byte_level(step, "pre_tokenizer");
        byte_level = true;
        if (step.value("use_regex", true)) {
          if (split) fail("pre_tokenizer has both a Split and a ByteLevel with use_regex=true (not supported)");
          split.emplace(kGpt2Pattern, origin_);
        }
      } else {
        fail("pre_tokenizer step " + step.dump() + " is not supported here");
      }
    }
    if (!byte_level) fail("pre_tokenizer has no ByteLevel step (only byte-level BPE is supported)");
    return split;
  }

  void check_decoder_and_post_processor() const {
    const nlohmann::json* d = section("decoder");
    if (d == nullptr || type_of(*d) != "ByteLevel") fail("decoder must be ByteLevel");
    if (const nlohmann::json* p = section("post_processor")) {
      if (type_of(*p) != "ByteLevel") fail("post_processor " + type_of(*p) + " is not supported (only ByteLevel or none)");
    }
    for (const char* key : {"truncation", "padding"}) {
      if (section(key) != nullptr) fail(std::string(key) + " is set; encoding with it is not supported");
    }
  }

  void fill_ids(Tokenizer& t) const {
    const TokenTable& vocab = t.bpe_.vocab();
    int64_t size = 0;
    for (size_t e = 0; e < vocab.size(); ++e) size = std::max<int64_t>(size, vocab.id(e) + 1);
    const nlohmann::json* added = section("added_tokens");
    if (added != nullptr && !added->is_array()) fail("added_tokens is not an array");
    if (added != nullptr) {
      for (const auto& a : *added) {
        if (!a.is_object() || !a.contains("id") || !a["id"].is_number_integer() || !a.contains("content") ||
            !a["content"].is_string() || a["content"].get<std::string>().empty()) {
          fail("added_tokens entry " + a.dump() + " needs an integer id and a non-empty content");
        }
        for (const char* flag : {"lstrip", "rstrip", "single_word", "normalized"}) {
          if (a.value(flag, false)) fail("added token " + a["content"].dump() + " has " + flag + "=true (not supported)");
        }
        const int64_t id = a["id"].get<int64_t>();
        if (id < 0 || id >= kMaxTokenId) fail("added token " + a["content"].dump() + " has id " + std::to_string(id) + " out of range");
        t.added_.push_back(AddedToken{static_cast<int32_t>(id), a["content"].get<std::string>(), a.value("special", false)});
        size = std::max<int64_t>(size, id + 1);
      }
    }
    t.tokens_.assign(static_cast<size_t>(size), std::string());
    t.is_added_.assign(static_cast<size_t>(size), 0);
    std::vector<bool> taken(static_cast<size_t>(size), false);
    for (size_t e = 0; e < vocab.size(); ++e) {
      const int32_t id = vocab.id(e);
      if (taken[id]) {
        fail("model.vocab gives id " + std::to_string(id) + " to both '" + t.tokens_[id] + "' and '" +
             std::string(vocab.token(e)) + "'");
      }
      taken[id] = true;
      t.tokens_[id] = vocab.token(e);
    }
    std::vector<bool> added_taken(static_cast<size_t>(size), false);
    for (uint32_t i = 0; i < t.added_.size(); ++i) {
      const AddedToken& a = t.added_[i];
      if (added_taken[a.id]) fail("added_tokens give id " + std::to_string(a.id) + " twice");
      // An added token may repeat a vocabulary entry, but only with the same content.
      if (taken[a.id] && t.tokens_[a.id] != a.content) {
        fail("added token '" + a.content + "' has id " + std::to_string(a.id) + ", which model.vocab gives to '" + t.tokens_[a.id] + "'");
      }
      added_taken[a.id] = true;
      t.tokens_[a.id] = a.content;
      t.is_added_[a.id] = a.special ? 2 : 1;
      t.added_by_first_byte_[static_cast<uint8_t>(a.content[0])].push_back(i);
    }
  }

  JsonScanner scan_;
  std::string origin_;
  bool have_model_ = false;
  bool ignore_merges_ = false;
  bool have_vocab_ = false;
  TokenTable vocab_;
  std::optional<BpeModel> bpe_;
  size_t merge_count_ = 0;
  std::vector<std::pair<std::string, std::string>> early_merges_;
  std::string token_;  // scratch: a string read before the next read_string
  nlohmann::json model_ = nlohmann::json::object();
  std::map<std::string, nlohmann::json> sections_;
};

Tokenizer Tokenizer::from_json(std::string_view json, const std::string& origin) {
  return TokenizerLoader(json, origin).load();
}

namespace {

// One read into a buffer of the file's size (a stream copy or a fresh mapping costs more).
std::string read_file(const std::filesystem::path& path) {
  std::ifstream in(path, std::ios::binary | std::ios::ate);
  if (!in) throw InputError(path.string() + ": cannot open");
  const std::streamoff size = in.tellg();
  if (size < 0) throw InputError(path.string() + ": cannot read its size");
  std::string bytes(static_cast<size_t>(size), '\0');
  in.seekg(0);
  if (!in.read(bytes.data(), size)) throw InputError(path.string() + ": read failed");
  return bytes;
}

// tokenizer_config.json matters only if it asks for a BOS token, which tokenizer.json's
// post-processor (not the config) adds in Hugging Face's fast tokenizers; refuse the mismatch.
void check_tokenizer_config(const std::filesystem::path& path) {
  nlohmann::json config;
  try {
    config = nlohmann::json::parse(read_file(path));
  } catch (const nlohmann::json::exception& e) {
    throw InputError(path.string() + ": not valid JSON (" + e.what() + ")");
  }
  if (!config.is_object()) throw InputError(path.string() + ": not a JSON object");
  if (config.value("add_bos_token", false)) {
    throw InputError(path.string() + ": add_bos_token=true is not supported (Qwen tokenizers add no BOS)");
  }
}

}  // namespace

Tokenizer Tokenizer::load(const std::filesystem::path& path) {
  std::filesystem::path json_path = path;
  if (std::filesystem::is_directory(path)) {
    json_path = path / "tokenizer.json";
    if (!std::filesystem::exists(json_path)) throw InputError(path.string() + ": no tokenizer.json in this directory");
    const auto config = path / "tokenizer_config.json";
    if (std::filesystem::exists(config)) check_tokenizer_config(config);
  }
  return from_json(read_file(json_path), json_path.string());
}

}  // namespace loopvla::tokenizer
