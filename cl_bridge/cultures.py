"""The in-silico cultures by name, behind one interface (stimulate, spikes): what the culture's data source and
the direct device are made of (docs/culture.md).

    projection  culture.Culture: Poisson channels, a designed topographic projection from the input electrodes
                to the motor regions, an optional reward-like three-factor plasticity (the first model; kept as a
                named variant: it plays well by construction, and its plasticity reads a label of the outcome)
    network     network.NetworkCulture: a spiking network on the array with a random wiring, network bursts,
                short-term depression and optional unsupervised STDP (the mechanistic model)
"""
from __future__ import annotations

from typing import Any, Mapping, Optional

import numpy as np

from cl_bridge.culture import Culture, CultureLayout, CultureParams
from cl_bridge.network import NetworkCulture, NetworkParams, sensory_motor_mapping

PROJECTION, NETWORK = "projection", "network"
MODELS = (PROJECTION, NETWORK)
DEFAULT_MODEL = PROJECTION


def check_model(model: str) -> str:
    if model not in MODELS:
        raise ValueError(f"culture model must be one of {', '.join(MODELS)}, got {model!r}")
    return model


def make_culture(layout: Optional[CultureLayout] = None, seed: int = 0, params: Optional[Mapping[str, Any]] = None,
                 plasticity: bool = False, model: str = DEFAULT_MODEL):
    """A culture of the named model; `params` are that model's parameters (a one-line error for unknown ones)."""
    if check_model(model) == NETWORK:
        return NetworkCulture(layout, seed, NetworkParams.from_dict(params or {}), plasticity)
    return Culture(layout, seed, CultureParams.from_dict(params or {}), plasticity)


def input_motor_mapping(culture) -> np.ndarray:
    """(16 inputs s0..s7 p0..p7, 2 motor regions up, down): how strongly each input electrode drives each motor
    read-out, as the model defines it (docs/culture.md, "The sensory -> motor mapping"): for the network, the
    summed direct E -> E weight from the neurons an input electrode records onto those of each motor region
    (network.sensory_motor_mapping); for the projection, its projection weights (a copy)."""
    if isinstance(culture, NetworkCulture):
        return sensory_motor_mapping(culture)
    return np.array(culture.weights, dtype=float)
