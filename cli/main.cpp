// The loopvla command: parses arguments and calls the libraries. Exit codes: 0 success,
// 1 a check that ran and failed (verify), 2 bad input or bad flags (with a message naming it).
#include <iostream>
#include <map>

#include "cli/commands.h"
#include "runtime/error.h"

int main(int argc, char** argv) {
  CLI::App app{"loopvla: convert, optimize, compile and verify LoopVLA robot policies"};
  app.require_subcommand(1);
  std::map<CLI::App*, loopvla::cli::Command> commands;
  auto add = [&](loopvla::cli::Command (*registrar)(CLI::App&)) {
    const size_t before = app.get_subcommands({}).size();
    loopvla::cli::Command run = registrar(app);
    commands[app.get_subcommands({})[before]] = std::move(run);
  };
  add(loopvla::cli::add_inspect);
  add(loopvla::cli::add_synth);
  add(loopvla::cli::add_run);
  add(loopvla::cli::add_print);
  add(loopvla::cli::add_convert);
  add(loopvla::cli::add_verify);
  add(loopvla::cli::add_optimize);
  add(loopvla::cli::add_codegen);
  add(loopvla::cli::add_build);
  add(loopvla::cli::add_tokenize);
  add(loopvla::cli::add_preprocess);

  try {
    app.parse(argc, argv);
  } catch (const CLI::CallForHelp& e) {
    return app.exit(e);
  } catch (const CLI::CallForAllHelp& e) {
    return app.exit(e);
  } catch (const CLI::ParseError& e) {
    app.exit(e);
    return 2;
  }
  try {
    for (auto& [sub, run] : commands) {
      if (sub->parsed()) return run();
    }
  } catch (const loopvla::InputError& e) {
    std::cerr << "loopvla: error: " << e.what() << "\n";
    return 2;
  } catch (const std::exception& e) {
    std::cerr << "loopvla: internal error (please report): " << e.what() << "\n";
    return 70;
  }
  return 2;
}
