"""The Markov rules: the sequential Glauber sweep of isolated networks
([the protocol: Glauber dynamics][glauber-dynamics]), the embodied sweep with its environment
slot, and block-Gibbs colour-class updates for sparse topologies. Each registers its eager form
as a backend."""
