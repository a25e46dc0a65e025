"""richpref: learning what a person wants a robot to do from rich queries.

Rich queries ask which of two trajectories a person prefers and which feature was most
responsible (Basu, Singhal, Dragan, "Learning from Richer Human Guidance", HRI 2018).
"""

__version__ = "0.1.0"
