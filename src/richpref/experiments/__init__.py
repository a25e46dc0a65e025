"""Simulated users, experiment runs and the demo."""

from richpref.extras import require

require("experiments", "richpref.experiments")
