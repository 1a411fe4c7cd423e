# recorder parameters (ROS 2 parameter-file format):
#   recorder --ros-args --params-file config/recorder.yaml -p output:=out/bag
# The key /**/recorder matches the node in any namespace (/seca by default, or
# wherever `-r __ns:=/rig2` moves it). Unknown keys are an error.
/**/recorder:
  ros__parameters:
    output: ""                 # bag directory to create; "" -> rosbag2_<date-time>
    compression: zstd          # zstd, lz4 or none (per MCAP chunk)
    chunk_size: 1048576        # uncompressed chunk bound [bytes]
    flush_period_s: 1.0        # at most this much is lost on SIGKILL [s]
    split_duration_s: 0.0      # new .mcap every N s of log time; 0 = never
    split_size_bytes: 0        # new .mcap beyond N bytes; 0 = never
    record_namespace: true     # also record topics discovered under the node namespace
    queue_depth: 10000         # keep-last depth per subscription (10 s at 1 kHz)
    discovery_period_s: 0.5    # graph polling for topics appearing late [s]
    diagnostics_period_s: 1.0  # /diagnostics period [s]
    topics:                    # recorded from the start; relative names follow __ns
      - motor/state
      - truth/load_torque
      - truth/clutch
      - rise/load_torque
      - pi/load_torque
      - rise/clutch
      - pi/clutch
      - motor/voltage_cmd
      - /diagnostics
      - /clock
