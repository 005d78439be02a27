"""The co-simulation engine: system description, plan, algorithms, stepping loops, execution, recording."""
