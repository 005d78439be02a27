"""The paper's experiments reproduced with the co-simulation."""
