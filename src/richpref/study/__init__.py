"""The paper's user study (Section 6) as a web app: FastAPI, SQLAlchemy, a canvas front end.

Needs the ``study`` extra (``pip install 'richpref[study]'``); without it, importing any of
its modules fails with one line that says so (:mod:`richpref.extras`).
"""

from richpref.extras import require

require("study", "richpref.study")
