"""A noisy position sensor: the test fixture of a model added from outside the product."""
