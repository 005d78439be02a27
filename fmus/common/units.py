"""The units used by vrtcosim variables, as FMI 2.0 BaseUnit exponents.

Every variable's ``unit`` string must be a key here; the build step writes the
matching ``<UnitDefinitions>`` into each modelDescription.xml.
"""

# unit -> exponents of (kg, m, s, A, K, mol, cd, rad); factor 1, offset 0
UNIT_DEFINITIONS = {
    "1": {},
    "m": {"m": 1},
    "s": {"s": 1},
    "kg": {"kg": 1},
    "N": {"kg": 1, "m": 1, "s": -2},
    "N.s": {"kg": 1, "m": 1, "s": -1},
    "V": {"kg": 1, "m": 2, "s": -3, "A": -1},
    "Hz": {"s": -1},
    "Hz/V": {"kg": -1, "m": -2, "s": 2, "A": 1},
    "V/m": {"kg": 1, "m": 1, "s": -3, "A": -1},
    "V.s/m": {"kg": 1, "m": 1, "s": -2, "A": -1},
    "m/s": {"m": 1, "s": -1},
    "m/s2": {"m": 1, "s": -2},
    "m2/s": {"m": 2, "s": -1},
    "m2.s": {"m": 2, "s": 1},
    "m2/s2": {"m": 2, "s": -2},
    "kg/m3": {"kg": 1, "m": -3},
    "m3": {"m": 3},
    "kg/m": {"kg": 1, "m": -1},
    "kg/s": {"kg": 1, "s": -1},
    "N/Hz2": {"kg": 1, "m": 1},
    "N/m": {"kg": 1, "s": -2},
    "rad": {"rad": 1},
    "rad/s": {"rad": 1, "s": -1},
}
