"""Topic names and message types of INTERFACES.md, in the default namespace ``/seca``.
Nodes use the relative names (``motor/state``) so ``__ns`` moves a whole rig;
bags and offline tools use the absolute ones."""

MOTOR_STATE = "/seca/motor/state"
TRUTH_LOAD = "/seca/truth/load_torque"
TRUTH_CLUTCH = "/seca/truth/clutch"
RISE_LOAD = "/seca/rise/load_torque"
PI_LOAD = "/seca/pi/load_torque"
RISE_CLUTCH = "/seca/rise/clutch"
PI_CLUTCH = "/seca/pi/clutch"
FUSED_LOAD = "/seca/fused/load_torque"
FUSED_CLUTCH = "/seca/fused/clutch"
FUSED_KISS = "/seca/fused/kiss_point"
TRUTH_KISS = "/seca/truth/kiss_point"
FUSED_SIGMA = "/seca/fused/clutch_sigma"        # σ(T̂c), σ(F̂n): SECA_MODEL.md §9
REFERENCE_CLUTCH = "/seca/reference/clutch"     # a measured Tc (a torque sensor)
VOLTAGE_CMD = "/seca/motor/voltage_cmd"
DIAGNOSTICS = "/diagnostics"
CLOCK = "/clock"

JOINT_STATE = "sensor_msgs/msg/JointState"
WRENCH_STAMPED = "geometry_msgs/msg/WrenchStamped"
FLOAT64 = "std_msgs/msg/Float64"
POINT_STAMPED = "geometry_msgs/msg/PointStamped"
DIAGNOSTIC_ARRAY = "diagnostic_msgs/msg/DiagnosticArray"
CLOCK_TYPE = "rosgraph_msgs/msg/Clock"

MOTOR_JOINT = "seca_motor"
MOTOR_FRAME = "seca_motor"
CLUTCH_FRAME = "seca_clutch"

ESTIMATE_TOPICS = (RISE_LOAD, PI_LOAD, RISE_CLUTCH, PI_CLUTCH)
FUSED_TOPICS = (FUSED_LOAD, FUSED_CLUTCH, FUSED_SIGMA)
TRUTH_TOPICS = (TRUTH_LOAD, TRUTH_CLUTCH)
# Transient-local (latched) topics: published at start and whenever the value changes.
KISS_TOPICS = (FUSED_KISS, TRUTH_KISS)
