# ROS 2 params file of the satqnet twin: all four nodes read it
#   ros2 launch satqnet_ros twin.launch.py [params_file:=...]
#   python -m satqnet_ros.<node> --ros-args --params-file config/twin.yaml
#
# The simulation is the `satqnet run` config, shared by every node:
#   config_file: a run config YAML ("" = config/baseline.yaml; relative paths
#                are tried against the working directory and config/)
#   overrides:   key.path=value strings, exactly like `satqnet run --set`
#   or single keys as nested parameters, e.g. `time: {horizon_s: 600.0}`
#   (applied after overrides; constellation.shells and ground.regions only
#   through overrides or config_file).
# These are read once at startup; every node must get the same values.
/**:
  ros__parameters:
    config_file: ""
    overrides: ["time.horizon_s=3600", "analysis.windows_s=[1, 10, 60, 3600]"]
    executor: events               # events | single

/**/orbit_node:
  ros__parameters:
    use_sim_time: true
    block_epochs: 64               # 64 = the batch engine's blocks (bit-identical positions)

/**/link_service_node:
  ros__parameters:
    use_sim_time: true

/**/connectivity_node:
  ros__parameters:
    use_sim_time: true

/**/controller_node:
  ros__parameters:
    use_sim_time: false            # the controller owns sim time
    mode: lockstep                 # lockstep | realtime | external
    real_time_factor: 1.0          # realtime: sim seconds per wall second
    resend_timeout_s: 2.0          # lockstep: resend /clock after this long without metrics
    lookahead_s: 600.0             # waits/forecast look-ahead, sim seconds
    forecast: true
    start_paused: false
    wait_for_pipeline: true
    write_run_dir: true
    out_dir: ""                    # "" = runs/<UTC timestamp>-<config hash>
    shutdown_when_done: true
    finish_timeout_s: 30.0
    connectivity_node: connectivity_node
