import sys

from torch_ising.cli import main

sys.exit(main())
