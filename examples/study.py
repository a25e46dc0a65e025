"""A user study end to end, in-process: a domain, a study database, participants, the analysis.

The same calls the web app makes for each request (``richpref study serve`` puts them behind
HTTP): register a participant, answer their training queries, validation items and the
questionnaire, then export every table and run the paper's analysis (Section 6). Here
simulated participants answer (``richpref.study.simulate``); in a lab or online study people
do, in their browser. Needs ``pip install 'richpref[study,gymnasium]'``. Run:
``python examples/study.py`` (a minute; ``--tiny``: seconds).
"""

import tempfile
from pathlib import Path

# --8<-- [start:example]
from _tiny import TINY, tiny

from richpref.domains import FeatureDomainConfig, GymnasiumSource, build_feature_domain
from richpref.domains.classic_control import PENDULUM
from richpref.study import analysis, report
from richpref.study.config import StudyConfig
from richpref.study.db import open_database
from richpref.study.service import Study, export_tables
from richpref.study.simulate import participant_for, run_participant

# The domain the participants are shown: Pendulum-v1's swings, as animated frames.
source = GymnasiumSource("Pendulum-v1", PENDULUM, horizon=10 if tiny() else 40)
domain = build_feature_domain(source, TINY if tiny() else FeatureDomainConfig())

with tempfile.TemporaryDirectory() as folder:
    # A study database (SQLite here; a postgresql+psycopg2:// URL works the same), migrated.
    engine, sessions = open_database(str(Path(folder) / "study.db"))
    config = StudyConfig(queries_per_block=3 if tiny() else 10, validation_items=2)
    study = Study(domain, sessions, config)  # the paper's two blocks: comparison, rich
    codes = [run_participant(study, participant_for(domain, k)) for k in range(4)]
    print(f"{len(codes)} participants finished: {', '.join(codes)}")

    # Every answer as tidy tables (what `richpref study export` writes), then Section 6.
    tables = export_tables(sessions)
    print({name: len(table) for name, table in tables.items()})
    result = analysis.analyze_tables(tables, domain, study.config, include_simulated=True)
    print(report.to_markdown(result))
    engine.dispose()
# --8<-- [end:example]
