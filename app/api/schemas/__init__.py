"""Request and response models of the HTTP API, apart from the tables (app/db/models.py)."""
