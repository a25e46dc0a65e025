"""The paper's constants, in one place: Basu, Singhal & Dragan, HRI 2018.

Sections are numbered as elsewhere in richpref: 5 is "Experiments in Simulation" (5.1
Experiment Design, 5.4 Realistic, Noisy Users, 5.5 Users with Different Noise Level from the
Model, 5.6 Users that Say "I don't know"), 6 the user study. This module imports nothing from
richpref, so every package may use it.
"""

PILOT_BETA_C_COMPARISON = 1.6
"""beta^c of comparison-only queries (beta^{c1}): the pilot study's maximum-likelihood
estimate (eq. 11), "1.6 and 5.65 for the baseline and for our algorithm" (Sec. 5.4)."""

PILOT_BETA_C_RICH = 5.65
"""beta^c of the comparison part of rich queries (beta^{c2}), from the same pilot (Sec. 5.4)."""

NOISY_BETA_F = 2.5
"""beta^f of the feature part of rich queries in the noisy experiments: "beta^f_m = 2.5, used
in the noisy model, is less than the estimated optimal value of 3.8 from pilot studies"
(Sec. 5.5; the Fig. 4 caption: beta^f_s = beta^f_m = 2.5)."""

PILOT_EPSILON = 0.066
"""epsilon of "I don't know" (eq. 8): "We recover from a pilot study ... a value for epsilon
at 0.066" (Sec. 5.6)."""

FIG4_BETA_C_COMPARISON = 5.0
"""beta^{c1} in the caption of Fig. 4 (the noisy scatter plot), which reverses the pilot's
ordering of the two beta^c."""

FIG4_BETA_C_RICH = 2.0
"""beta^{c2} in the caption of Fig. 4."""

MEASURES = ("p_truth", "close_mass", "map_alignment", "regret")
"""The four dependent measures (Sec. 5.1), as keys of
:func:`richpref.learning.all_measures`: P(theta_GT); the belief mass on
``{theta : theta . theta_GT > 0.9}``; theta_GT . theta_hat for the MAP theta_hat; regret in
the test environments."""
