"""The ``torch-ising`` subcommands: one module per subcommand, each an argument parser over one
library function (the library never imports this package)."""
