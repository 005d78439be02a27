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
