"""The driving domain: car kinematics, the seven features, trajectory optimisation (JAX)."""

from richpref.extras import require

require("driving", "richpref.driving")
