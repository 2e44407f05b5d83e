add_library(loopvla_passes
  attach_heads.cpp
  dce.cpp
  flops.cpp
  fold_cse.cpp
  fold_constants.cpp
  fusion.cpp
  fusion_norm.cpp
  calibrate.cpp
  calibration_inputs.cpp
  cast_bf16.cpp
  quantize.cpp
  loop_spec.cpp
  loopvla_passes.cpp
  memory_plan.cpp
  pass_manager.cpp
)
target_link_libraries(loopvla_passes PUBLIC loopvla_interpreter loopvla_graph loopvla_runtime_io loopvla_runtime PRIVATE Eigen3::Eigen Ceres::ceres)
