"""The driving domain: car kinematics, the seven features, trajectory optimisation (JAX)."""

from richpref.extras import require

require("driving", "richpref.driving")

from richpref import compilation  # noqa: E402  (after the check: it imports JAX)

compilation.enable()  # kernels compiled once are reused by the next process
