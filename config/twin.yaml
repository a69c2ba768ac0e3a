# ROS 2 params file of the satqnet twin: the simulation config all four nodes share
#   ros2 launch satqnet_ros twin.launch.py [params_file:=...] [namespace:=...]
#   python -m satqnet_ros.<node> --ros-args --params-file config/twin.yaml [-p name:=value ...]
#
# Only the shared simulation config lives here; every node-specific parameter
# has its default in the node's declaration (`ros2 param describe`), so `-p`
# after --params-file (or a second params file) sets it as ROS users expect:
#   controller_node: mode lockstep|realtime|external, real_time_factor 1.0,
#     lockstep_window 8, resend_timeout_s 2.0, lookahead_s 600.0, forecast true, start_paused false,
#     wait_for_pipeline true, write_run_dir true, out_dir "" (runs/<UTC
#     timestamp>-<config hash>-<namespace>, unique), shutdown_when_done true,
#     finish_timeout_s 30.0; use_sim_time false (it publishes the clock)
#   orbit_node: block_epochs 64 (the batch engine's blocks, bit-identical positions)
#   every node: executor events|single (events); the three pipeline nodes
#     default to use_sim_time true
#
# The simulation is the `satqnet run` config:
#   config_file: a run config YAML ("" = config/baseline.yaml; relative paths
#                are tried against the working directory and config/)
#   overrides:   key.path=value strings, exactly like `satqnet run --set`
#   or single keys as nested parameters, e.g. `time: {horizon_s: 600.0}`
#   (applied after overrides; constellation.shells and ground.regions only
#   through overrides or config_file).
# These are read once at startup (read-only parameters); every node must get
# the same values: the controller refuses stages whose config hash differs.
/**:
  ros__parameters:
    config_file: ""
    overrides: ["time.horizon_s=3600", "analysis.windows_s=[1, 10, 60, 3600]"]
