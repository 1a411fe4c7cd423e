"""Where motor-state samples come from: one contract (:mod:`seca_ros.sources.base`), one
implementation per kind of source (the simulator, a CAN bus, a CAN log, a bag), chosen
by configuration, as python-can's ``BusABC`` and ``LogReader`` are."""
