"""Settings of the authors' public code, for reproducing their reading of the paper.

Basu, Singhal & Dragan's repository (``github:Chandrayee/Learning-from-Richer-Guidance``,
commit ``25d9ef2``; file:line below refer to it, and ``docs/authors-code.md`` checks each
against the code). These are not the paper's equations or our defaults: richpref uses them
only in the presets and domain whose names start with ``authors``. Like :mod:`richpref.paper`
this module imports nothing from richpref, so every package may use it.
"""

AUTHORS_BETA_C_COMPARISON = 2.0
"""beta_c of the comparison-only noisy runs, user and model (``baseline.py:95-96``,
``testDrive.py:373``)."""

AUTHORS_BETA_C_RICH = 5.0
"""beta_c of the rich (and skip) noisy runs, user and model (``cirlf_eps.py:67-70``)."""

AUTHORS_BETA_F = 2.5
"""beta_f of the rich noisy runs, user and model, and the model's beta_f in the beta_f sweep
(``cirlf_eps.py:67-70``, ``cirlf_noeps.py:96-99``)."""

AUTHORS_SWEEP_BETA_C = 100.0
"""beta_c of user and model in the beta_f sweep (``cirlf_noeps.py:96-99``)."""

AUTHORS_SWEEP_BETA_F_USER = (0.01, 1.465, 5.0, 10.0, 30.0, 40.0)
"""The simulated user's beta_f values listed for the sweep (``cirlf_noeps.py:90``)."""

AUTHORS_ORACLE_BETA = 100.0
"""The model's beta_c and beta_f in the oracle runs, whose answers are noise-free argmaxes
(``cirlftestindices.py:77-80,130-138``, ``baselinetestindices.py:85-86``)."""

AUTHORS_EPSILON = 0.06
"""The skip threshold of user and model (``cirlf_eps.py:71-72``)."""

AUTHORS_DELTA_SCALES = (1.0, 0.48, 0.27, 0.42, 0.2, 0.8, 0.00124)
"""The fixed divisors of the raw feature difference, in feature order, before
``k / max(1, |k|)`` (``world.py:268-272``, ``cirlf_noeps.py:83``)."""
