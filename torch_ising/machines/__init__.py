"""Boltzmann machines as ``torch.nn`` modules over the library's parameters: masked symmetric
couplings, exact differentiable likelihood for small networks, sampling through the sampler
core."""
