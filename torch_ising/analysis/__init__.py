"""Estimators and figures: entropies of unit groups, spline derivatives (heat capacity,
susceptibility), beta sweeps, Zipf counts, goal rates, task difficulty, finite-size scaling
([the protocol: measurements][measurements])."""
