"""The HTTP service: FastAPI front door over a Redis job queue (RQ); see service/app.py."""
