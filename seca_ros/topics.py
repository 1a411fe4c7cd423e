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
FUSED_CLUTCH_SIGMA = "/seca/fused/clutch_sigma"
REFERENCE_CLUTCH = "/seca/reference/clutch"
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
FUSED_TOPICS = (FUSED_LOAD, FUSED_CLUTCH)
TRUTH_TOPICS = (TRUTH_LOAD, TRUTH_CLUTCH)
# Transient-local (latched) topics: published at start and whenever the value changes.
KISS_TOPICS = (FUSED_KISS, TRUTH_KISS)

# Every topic of the INTERFACES.md table and its type, in the table's order: the one
# list that the live view's default topics come from (a new contract topic joins here).
CONTRACT_TYPES: dict[str, str] = {
    MOTOR_STATE: JOINT_STATE,
    TRUTH_LOAD: WRENCH_STAMPED,
    TRUTH_CLUTCH: WRENCH_STAMPED,
    RISE_LOAD: WRENCH_STAMPED,
    PI_LOAD: WRENCH_STAMPED,
    RISE_CLUTCH: WRENCH_STAMPED,
    PI_CLUTCH: WRENCH_STAMPED,
    FUSED_LOAD: WRENCH_STAMPED,
    FUSED_CLUTCH: WRENCH_STAMPED,
    FUSED_KISS: POINT_STAMPED,
    TRUTH_KISS: POINT_STAMPED,
    FUSED_CLUTCH_SIGMA: WRENCH_STAMPED,
    REFERENCE_CLUTCH: WRENCH_STAMPED,
    VOLTAGE_CMD: FLOAT64,
    DIAGNOSTICS: DIAGNOSTIC_ARRAY,
    CLOCK: CLOCK_TYPE,
}
