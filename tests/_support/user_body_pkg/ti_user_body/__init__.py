"""A user's package with one torch-ising body (``ti_user_body.bodies.PENDULUM``)."""
