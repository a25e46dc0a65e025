"""The driving domain: car kinematics, the seven features, trajectory optimisation (JAX)."""
