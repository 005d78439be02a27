"""Ocean unit: current from a Pierson-Moskowitz sea at depth (physics.py), and its FMU slave (slave.py)."""
