"""The paper\x27s experiments reproduced with the co-simulation (issue 4)."""
