// Each subcommand registers its options on the app and returns the function that runs it.
#pragma once

#include <functional>

#include <CLI/CLI.hpp>

namespace loopvla::cli {

using Command = std::function<int()>;

Command add_inspect(CLI::App& app);
Command add_synth(CLI::App& app);
Command add_run(CLI::App& app);
Command add_print(CLI::App& app);
Command add_convert(CLI::App& app);
Command add_verify(CLI::App& app);
Command add_optimize(CLI::App& app);
Command add_codegen(CLI::App& app);
Command add_build(CLI::App& app);
Command add_tokenize(CLI::App& app);
Command add_preprocess(CLI::App& app);

}  // namespace loopvla::cli
