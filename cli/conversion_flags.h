// The conversion flags (loop structure, tokens, heads), registered by `convert` and by `print`,
// whose `--passes convert` runs the same pipeline.
#pragma once

#include <string>

#include <CLI/CLI.hpp>

#include "pipeline/convert.h"

namespace loopvla::cli {

struct ConversionFlags {
  ConvertOptions options;
  std::string heads, action_ids, sufficiency_ids, image_grids;
  bool no_heads = false;
  std::string heads_final_norm;  // on | off; empty: the profile's
  CLI::App* app = nullptr;       // to tell the flags given from the profile's defaults
};

void add_conversion_flags(CLI::App* sub, ConversionFlags& flags);
// The options the flags say, checked for contradictions (InputError).
ConvertOptions conversion_options(const ConversionFlags& flags);

}  // namespace loopvla::cli
