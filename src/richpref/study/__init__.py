"""The paper's user study (Section 6) as a web app: FastAPI, SQLAlchemy, a canvas front end."""
