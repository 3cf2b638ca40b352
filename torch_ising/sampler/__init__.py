"""The one sampler core and what it runs: [`Chains`][torch_ising.sampler.core.Chains],
[`run`][torch_ising.sampler.core.run] and [`Sampler`][torch_ising.sampler.core.Sampler]; the
recorders and their accumulators; the backend registry; the Markov rules (``rules``) and the
compiled backends (``backends``)."""
