// `loopvla tokenize`: text to token ids (ready for `run --tokens`) and ids back to text, with
// the tokenizer.json of a tokenizer fixture or a Hugging Face model directory.
#include <fstream>
#include <iostream>
#include <iterator>
#include <memory>

#include <nlohmann/json.hpp>

#include "cli/commands.h"
#include "cli/flag_lists.h"
#include "runtime/error.h"
#include "runtime/tokenizer/tokenizer.h"

namespace loopvla::cli {
namespace {

// The file's bytes exactly: a trailing newline is part of the text.
std::string read_text_file(const std::string& path) {
  std::ifstream in(path, std::ios::binary);
  if (!in) throw InputError("--text-file: cannot open " + path);
  std::string text((std::istreambuf_iterator<char>(in)), std::istreambuf_iterator<char>());
  if (in.bad()) throw InputError("--text-file: read failed: " + path);
  return text;
}

std::vector<int32_t> parse_ids(const std::string& list) {
  std::vector<int32_t> ids;
  for (const int64_t id : parse_int_list(list, "--decode")) {
    if (id < 0 || id > INT32_MAX) throw InputError("--decode: id " + std::to_string(id) + " is out of range");
    ids.push_back(static_cast<int32_t>(id));
  }
  return ids;
}

}  // namespace

Command add_tokenize(CLI::App& app) {
  struct Args {
    std::string dir, text, text_file, decode;
    bool json = false, skip_special = false;
  };
  auto args = std::make_shared<Args>();
  CLI::App* sub = app.add_subcommand("tokenize", "Text to token ids (or --decode ids to text) with a tokenizer.json");
  sub->add_option("TOKENIZER_DIR", args->dir, "directory with tokenizer.json (a tokenizer or an HF model directory)")->required();
  auto* text = sub->add_option("--text", args->text, "the text (UTF-8)");
  auto* file = sub->add_option("--text-file", args->text_file, "a file whose bytes are the text (nothing stripped)");
  auto* decode = sub->add_option("--decode", args->decode, "comma-separated ids to turn back into text");
  text->excludes(file)->excludes(decode);
  file->excludes(decode);
  sub->add_flag("--json", args->json, "print only a JSON object: {\"ids\", \"tokens\"} (or {\"text\"} with --decode)");
  sub->add_flag("--skip-special-tokens", args->skip_special, "--decode: drop the added tokens marked special");
  return [args, text, file, decode] {
    if (text->count() + file->count() + decode->count() != 1) {
      throw InputError("give exactly one of --text, --text-file and --decode");
    }
    if (args->skip_special && decode->count() == 0) throw InputError("--skip-special-tokens goes with --decode");
    const tokenizer::Tokenizer tok = tokenizer::Tokenizer::load(args->dir);
    if (decode->count() > 0) {
      const std::string decoded = tok.decode(parse_ids(args->decode), args->skip_special);
      if (args->json) std::cout << nlohmann::json{{"text", decoded}}.dump() << "\n";
      else std::cout << decoded << "\n";
      return 0;
    }
    const std::vector<int32_t> ids = tok.encode(file->count() > 0 ? read_text_file(args->text_file) : args->text);
    if (args->json) {
      nlohmann::json tokens = nlohmann::json::array();
      for (const int32_t id : ids) tokens.push_back(tok.id_to_token(id));
      std::cout << nlohmann::json{{"ids", ids}, {"tokens", tokens}}.dump() << "\n";
      return 0;
    }
    for (size_t i = 0; i < ids.size(); ++i) std::cout << (i ? "," : "") << ids[i];
    std::cout << "\n";
    return 0;
  };
}

}  // namespace loopvla::cli
