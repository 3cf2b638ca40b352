"""Learning rules as data and the critical learner: Boltzmann learning towards targets derived
from measured moments ([the protocol: critical learning][critical-learning])."""
