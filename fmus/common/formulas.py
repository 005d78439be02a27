"""Physical formulas shared by several units (defined once; each FMU ships a copy of common/)."""
import math


def slug_cv(rho: float, D: float, L: float) -> float:
    """Eq. (1) coefficient: T_ss = C_v f^2 with C_v = rho pi^3/16 L^2 D^2 [N/Hz^2].

    From the slug model with a sinusoidal exit velocity U_j = pi f L sin(2 pi f t)
    during expulsion: mean momentum flux rho (pi D^2/4) U_max^2 / 4.
    """
    return rho * math.pi ** 3 / 16.0 * L * L * D * D


def drag_constant(rho: float, diameter: float, aspect_ratio: float, drag_coefficient: float) -> float:
    """C_d = 1/2 rho S C_D [kg/m] with S = sigma d^2, the projected area of a cylinder in cross flow."""
    return 0.5 * rho * aspect_ratio * diameter ** 2 * drag_coefficient


def steady_thrust_coefficient(rho: float, nozzle_diameter: float, stroke_ratio: float) -> float:
    """C_v of eq. 1 from the nozzle diameter D and the stroke ratio L/D (L = (L/D) D) [N/Hz^2]."""
    return slug_cv(rho, nozzle_diameter, stroke_ratio * nozzle_diameter)


#: conventions of the drag linearisation C_d v|v| ~ C2 v about a trim velocity
LINEARIZATIONS = ("secant", "tangent")


def linear_drag(C_d: float, trim_velocity: float, kind="secant") -> float:
    """C2 [kg/s]: ``"secant"`` C_d |v_trim| (eq. 10/15) or ``"tangent"`` 2 C_d |v_trim| (small-signal slope).

    ``kind`` may also be the controller parameter ``linearization``'s code (0 = secant, 1 = tangent).
    """
    name = LINEARIZATIONS[kind] if isinstance(kind, int) and 0 <= kind < 2 else kind
    if name not in LINEARIZATIONS:
        raise ValueError(f"'kind' = {kind!r} must be 'secant' or 'tangent' (or 0, 1)")
    return (2.0 if name == "tangent" else 1.0) * C_d * abs(trim_velocity)
