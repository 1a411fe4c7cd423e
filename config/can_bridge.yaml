# can_bridge parameters (ROS 2 parameter-file format):
#   can_bridge --ros-args --params-file config/seca_params.yaml --params-file config/can_bridge.yaml
# The key is /**/can_bridge so it matches the node in any namespace (/seca by
# default, or wherever `-r __ns:=/rig2` moves it); a bare `can_bridge:` would only
# match a node in the root namespace. sensor.encoder_counts and sensor.sample_period
# come from seca_params.yaml's `/**` section.
/**/can_bridge:
  ros__parameters:
    interface: socketcan      # python-can interface: socketcan, pcan, kvaser, vector, slcan, virtual
    channel: can0
    bitrate: 1000000          # [bit/s]; socketcan takes it from the link (ip link set ... bitrate)
    listen_only: true         # never ACK or transmit where the interface allows (see io/can_bus.py)
    dbc_file: ""              # '' = the shipped config/seca_motor.dbc
    reanchor_threshold: 0.005 # [s] drift between stamps and receive times before re-anchoring
    reanchor_frames: 50       # encoder frames a late drift must persist (ignores stalls)
    pair_window: 2            # [samples] how long a frame waits for its partner
    qos_depth: 1000           # /seca/motor/state: reliable, keep-last 1000 (1 s at 1 kHz)
    diagnostics_period: 1.0   # [s]
    stale_timeout: 0.5        # [s] without frames -> WARN
    reconnect_min: 0.1        # [s] first retry after a bus failure, doubling up to
    reconnect_max: 2.0        # [s]
    reference_message: ""     # a torque sensor's DBC message on this bus -> reference/clutch
    reference_signal: ""      # its signal carrying the clutch torque [N m] ('' '' = off)
