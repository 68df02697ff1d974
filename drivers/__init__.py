"""DAQ backends: NI-DAQmx, simulated rig, replay. Never imports Qt."""
