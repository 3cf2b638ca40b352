"""The critical two-dimensional Ising lattice behind the reference distribution P(c): its
sampler, its exact finite-lattice solution, and the distribution itself
([the protocol: reference correlations][reference-correlations])."""
