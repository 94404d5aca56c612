"""The CL bridge's settings: what a session passes as the agent parameters `agent.<name>` of agent 'cl'.

Every field has a typed default and is checked on creation with a one-line ValueError, so a bad value stops a
session before any device is opened.
"""
from __future__ import annotations

import math
from dataclasses import dataclass, fields

from cl_bridge.hardware import (FRAME_US, MAX_CHANNELS_PER_ELECTRODE, MAX_CHARGE_PER_S_PC, MAX_CURRENT_UA,
                                MAX_TOTAL_CURRENT_UA, MIN_LEAD_US)
from stim_encoder.encoding import RIG_MAXIMA

DEVICE_SOURCE = "device"  # the device's own data: a CL1's neurons; on cl-sdk's simulator its default source
NOISE_SOURCE = "noise"  # cl-sdk's default simulator source: Poisson noise that ignores stimulation
CULTURE_SOURCE = "culture"  # this project's responsive in-silico culture (cl_bridge/culture.py)
SOURCES = (DEVICE_SOURCE, NOISE_SOURCE, CULTURE_SOURCE)  # noise and culture exist only on the simulator
# the culture source's models (cl_bridge/cultures.py): the designed projection, or the spiking network
CULTURE_MODELS = ("projection", "network")

# mV -> uA. The rig's frames carry volts (the 2022 rig stimulated in voltage); the CL SDK is current-controlled
# and gives no electrode impedance, so the conversion is a stated, configurable choice (docs/cl_bridge.md):
# 0.015 uA/mV puts the rig's strongest pulse, the miss feedback's 150 mV, at 2.25 uA, 75% of the 3 uA limit,
# and the 75 mV sensory pulses at 1.125 uA.
DEFAULT_UA_PER_MV = 0.015
# The largest gain that keeps the rig's strongest amplitude within the current limit (0.02 uA/mV).
MAX_UA_PER_MV = MAX_CURRENT_UA / RIG_MAXIMA.max_amplitude_mv


@dataclass(frozen=True)
class BridgeSettings:
    layout: str = ""  # path of a layout file; '' = the default layout (cl_bridge/default_layout.json)
    ua_per_mv: float = DEFAULT_UA_PER_MV  # uA of current per mV of the frame's amplitude
    source: str = DEVICE_SOURCE  # 'device' (the device's own), or a simulator's source: 'noise' or 'culture'
    plasticity: bool = False  # the culture's plasticity (culture source only): the model's own rule
    culture_model: str = "projection"  # the culture source's model: 'projection' or 'network' (docs/culture.md)
    lead_us: int = MIN_LEAD_US  # the SDK's lead time of each pulse
    visualisation: bool = False  # the SDK's visualisation server (off unless asked)
    record: bool = True  # the device's own recording of the session beside the MCAP (cl_bridge.neural_record)
    record_raw: bool = False  # ... with the raw samples too (64 x 25 kHz int16: ~3.8 GB per 20 minutes)
    # the aggregate limits (cl_bridge.hardware): each may be lowered, never raised
    max_channels_per_electrode: int = MAX_CHANNELS_PER_ELECTRODE  # channels one rig electrode drives together
    max_total_current_ua: float = MAX_TOTAL_CURRENT_UA  # sum of |I| over all channels at any instant
    max_charge_per_s_nc: float = MAX_CHARGE_PER_S_PC / 1000  # charge over all channels in any 1 s

    def __post_init__(self) -> None:
        for f in fields(self):
            value = getattr(self, f.name)
            ok = {"str": isinstance(value, str), "bool": isinstance(value, bool),
                  "int": isinstance(value, int) and not isinstance(value, bool),
                  "float": isinstance(value, (int, float)) and not isinstance(value, bool)}[f.type]
            if not ok:
                raise ValueError(f"cl bridge setting {f.name} must be a {f.type}, got {value!r}")
        if not (math.isfinite(self.ua_per_mv) and 0 < self.ua_per_mv
                and RIG_MAXIMA.max_amplitude_mv * self.ua_per_mv <= MAX_CURRENT_UA):
            raise ValueError(f"cl bridge setting ua_per_mv must be in (0, {MAX_UA_PER_MV:g}] so that the rig's "
                             f"{RIG_MAXIMA.max_amplitude_mv:g} mV stays within {MAX_CURRENT_UA:g} uA, "
                             f"got {self.ua_per_mv!r}")
        if self.source not in SOURCES:
            raise ValueError(f"cl bridge setting source must be one of {', '.join(SOURCES)}, got {self.source!r}")
        if self.culture_model not in CULTURE_MODELS:
            raise ValueError(f"cl bridge setting culture_model must be one of {', '.join(CULTURE_MODELS)}, "
                             f"got {self.culture_model!r}")
        if self.lead_us < MIN_LEAD_US or self.lead_us % FRAME_US:
            raise ValueError(f"cl bridge setting lead_us must be a multiple of {FRAME_US} us >= {MIN_LEAD_US}, "
                             f"got {self.lead_us!r}")
        for name, top in (("max_channels_per_electrode", MAX_CHANNELS_PER_ELECTRODE),
                          ("max_total_current_ua", MAX_TOTAL_CURRENT_UA),
                          ("max_charge_per_s_nc", MAX_CHARGE_PER_S_PC / 1000)):
            value = getattr(self, name)
            if not (math.isfinite(value) and 0 < value <= top):
                raise ValueError(f"cl bridge setting {name} must be in (0, {top:g}]: it can be lowered, never "
                                 f"raised, got {value!r}")
