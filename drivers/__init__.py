"""DAQ backends: NI-DAQmx, simulated rig, replay. Never imports Qt.

    drivers.base        Backend (the one interface), Block, ChannelCalibration, DaqFault & co.
    drivers.nidaq       NiDaqBackend + rig configuration (TOML) for an NI CompactDAQ
    drivers.simrig      SimRigEngine (shaker + damper + signal chain) and simulate_session()
    drivers.simbackend  SimBackend: the simulated rig streaming, real time or as fast as possible
    drivers.replay      ReplayBackend: a recorded session played back
    drivers.shaker      slider-crank kinematics; drivers.signal_chain: noise, ADC, offsets, delay
"""
