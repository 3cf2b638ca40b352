"""The guarded protocols that write result folders: the reference correlations of the critical
lattice, critical learning of isolated networks, their heat capacity, and embodied training.
Each holds the output-folder guard, so every caller gets the same checks, resume and files."""
