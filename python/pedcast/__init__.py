"""pedcast from Python: pedestrian trajectory forecasts whose uncertainty includes the
noise of the sensor that did the tracking.

    import pedcast
    w = pedcast.read_scene("hotel")             # ETH/UCY scenes, VRU behaviours, scenarios
    m = pedcast.load("loo-hotel-ensemble")      # a shipped name, a NAME.json, "kf" or "cv"
    fc = m.forecast(w.measured(5.0), r_level=5.0)
    pedcast.metrics(fc, w.future)               # ade, fde, nll, picp_pred, picp_total, mace

See docs/python.md in the repository for the whole API.
"""

from ._pedcast import Forecasts, MetricsAccumulator, Model, Predictor, Windows, load, metrics, read_csv, read_mcap, read_scene

__all__ = [
    "Forecasts",
    "MetricsAccumulator",
    "Model",
    "Predictor",
    "Windows",
    "load",
    "metrics",
    "read_csv",
    "read_mcap",
    "read_scene",
]
