"""The onboard program: ``uavf onboard`` (driver around the autonomy core) and the ``uavf`` command line."""
