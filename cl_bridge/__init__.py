"""The CL bridge: Cortical Labs' CL API (a CL1, or cl-sdk's simulator) in place of the rig's agent. Each
stimulation frame of the rig becomes biphasic, charge-balanced current pulses on the channels of an electrode
layout (`layout`, `pulses`); every pulse passes this package's own check of the CL limits before any call that
stimulates (`safety`); the spikes of the two motor regions over the frame's window become the contract's motor
signal (`motor`). `bridge.ClBridge` ties these together per frame without ROS; `settings` holds the bridge's
parameters. Only `device` (and the culture's data source) import `cl`: everything else runs and is tested
without it (docs/cl_bridge.md).
"""
