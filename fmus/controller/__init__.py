"""Controller unit: PD (eq. 16) or observer law (eq. 18) with a realisable fluid-velocity observer."""
