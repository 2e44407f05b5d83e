add_executable(loopvla
  main.cpp
  cmd_codegen.cpp
  cmd_convert.cpp
  cmd_inspect.cpp
  cmd_optimize.cpp
  cmd_preprocess.cpp
  cmd_run.cpp
  cmd_synth.cpp
  cmd_tokenize.cpp
  cmd_verify.cpp
  conversion_flags.cpp
  flag_lists.cpp
)
target_link_libraries(loopvla PRIVATE loopvla_pipeline loopvla_importer loopvla_passes loopvla_interpreter loopvla_verify loopvla_codegen loopvla_tokenizer CLI11::CLI11)
