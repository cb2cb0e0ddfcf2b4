"""The REST API: FastAPI routes, pydantic schemas, access and timing middlewares."""
