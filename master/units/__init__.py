"""Unit kinds the engine steps: the unit interface, FMUs, Python physics units, isolated units."""
