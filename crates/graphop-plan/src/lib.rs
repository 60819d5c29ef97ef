//! TD-MPC2-style MPPI planning over graph world models with a per-morphology action dimension.
