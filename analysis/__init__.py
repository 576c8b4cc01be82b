"""Analysis of return maps: fixed points, Jacobians, multipliers, Jury, sweeps."""
