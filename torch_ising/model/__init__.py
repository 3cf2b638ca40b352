"""The Ising model itself: topologies (which couplings and fields exist), batched parameters,
the energy and local fields, and exact enumeration for small networks (the oracle every sampler
is tested against)."""
