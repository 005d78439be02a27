"""The numbers the paper prints that the experiments use as defaults and the claims compare with, once.

Light on purpose (no numpy). The model's own defaults are the design's (:class:`vrtcosim.design.Design`);
these are the paper's, which the claims keep even when a user changes the design.
"""
from __future__ import annotations

#: Paper values used as defaults by the experiments (Sec. IV, VI-B, VII)
PAPER = {
    "tau_star": 0.38,  # normalized thrust time constant (Fig. 8/9 mean)
    "eta": 4.0,  # pulsation amplitude / mean thrust (Sec. IV)
    "stroke_ratio": 5.0,  # L/D (Sec. III)
    "pd_gain": 4.0,  # K of eq. 16 (Sec. VI-B)
    "pd_derivative_time": 0.75,  # T_D of eq. 16 [s]
    "filter_cutoff": 8.0,  # observer low-pass cutoff [rad/s] (Sec. VII)
    "load_cell_rate": 10_000.0,  # load cell sampling rate [Hz] (Sec. III)
}


__all__ = ["PAPER"]
