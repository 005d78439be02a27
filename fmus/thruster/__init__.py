"""Thruster unit: a bidirectional vortex-ring thruster pair (Krieg & Mohseni 2010, Sec. II-IV).

``physics`` holds the pure-numpy model (usable without FMI: fits, emulators, linear
models); ``slave`` the thin pythonfmu wrapper built into Thruster.fmu.
"""
