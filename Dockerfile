# The service image: API (`goalmotion serve`) and workers (`goalmotion worker`) run the same
# image with different commands (see docker-compose.yml).
#
#   docker build -t goalmotion .
#   docker build --build-arg TORCH_INDEX_URL=<a CPU-only torch wheel index> -t goalmotion .
#
# Third-party data (body mesh, scenes) is not in the image: mount ../shared/data at /data.

# ---- the web client (clients/web -> dist)
FROM node:20-slim AS web
WORKDIR /web
COPY clients/web/package.json clients/web/package-lock.json ./
RUN npm ci --no-audit --no-fund --loglevel=error
COPY clients/web/ ./
RUN npx vite build --logLevel warn

# ---- Python: the project installed in place (editable), so /app is its root
FROM python:3.11-slim
ENV PYTHONDONTWRITEBYTECODE=1 PYTHONUNBUFFERED=1 PIP_DISABLE_PIP_VERSION_CHECK=1 \
    PIP_NO_CACHE_DIR=1
RUN apt-get update \
 && apt-get install -y --no-install-recommends libgomp1 \
 && rm -rf /var/lib/apt/lists/*
WORKDIR /app
ARG TORCH_INDEX_URL=
COPY pyproject.toml README.md ./
RUN if [ -n "$TORCH_INDEX_URL" ]; then \
      pip install --index-url "$TORCH_INDEX_URL" "torch==$(sed -n 's/.*"torch==\([^"]*\)".*/\1/p' pyproject.toml)"; \
    fi
COPY cli ./cli
COPY bench ./bench
COPY models ./models
COPY jobs ./jobs
COPY service ./service
COPY worker ./worker
COPY openapi.yaml ./
RUN pip install -e . && useradd --create-home --uid 10001 goalmotion \
 && mkdir -p /cache /data && chown goalmotion /cache
COPY --from=web /web/dist ./clients/web/dist
USER goalmotion
ENV GOALMOTION_DATA_DIR=/data GOALMOTION_CACHE_DIR=/cache GOALMOTION_HOST=0.0.0.0 \
    GOALMOTION_PORT=8000
EXPOSE 8000
HEALTHCHECK --interval=10s --timeout=3s --start-period=30s \
  CMD python -c "import urllib.request; urllib.request.urlopen('http://127.0.0.1:8000/healthz')"
CMD ["goalmotion", "serve"]
