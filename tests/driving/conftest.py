from tests.conftest import SMALL  # noqa: F401  (the driving tests import it from here)
