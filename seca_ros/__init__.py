"""seca_ros: HIL clutch-torque estimation for a self-energizing clutch actuator."""

__version__ = "0.2.1"
