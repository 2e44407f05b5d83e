#include "cli/flag_lists.h"

#include <sstream>
#include <stdexcept>

#include "runtime/error.h"

namespace loopvla::cli {

std::vector<std::string> split_list(const std::string& text) {
  std::vector<std::string> items;
  std::stringstream in(text);
  std::string item;
  while (std::getline(in, item, ',')) {
    if (!item.empty()) items.push_back(item);
  }
  return items;
}

std::vector<int64_t> parse_int_list(const std::string& text, const std::string& flag) {
  std::vector<int64_t> values;
  for (const std::string& item : split_list(text)) {
    try {
      size_t used = 0;
      values.push_back(std::stoll(item, &used));
      if (used != item.size()) throw std::invalid_argument(item);
    } catch (const std::exception&) {
      throw InputError(flag + ": '" + item + "' is not an integer");
    }
  }
  if (values.empty()) throw InputError(flag + ": no values given");
  return values;
}

}  // namespace loopvla::cli
