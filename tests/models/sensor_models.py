"""Registers the test's fifth model the way a user's package would: ``VRTCOSIM_MODELS=sensor_models``
(with this folder on ``PYTHONPATH``), or an entry point ``sensor = "sensor_models"`` in the group
``vrtcosim.models``.  The folder may live anywhere; the identifier is written, not derived."""
from pathlib import Path

from vrtcosim.units.models import Model

VRTCOSIM_MODELS = [Model(name="sensor", identifier="PositionSensor", folder=Path(__file__).parent / "position_sensor")]
