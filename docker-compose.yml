# Redis (AOF on), the API, and workers that scale:
#
#   docker compose up --build                      # http://localhost:8000
#   docker compose up --build --scale worker=2     # two workers (one torch thread each)
#
# Workers elsewhere need only the Redis URL and the scene cache's store (this volume, or the
# same directory shared over the network): see the README.
name: goalmotion

x-service: &service
  image: goalmotion:latest
  build: .
  environment:
    REDIS_URL: redis://redis:6379/0
    GOALMOTION_DATA_DIR: /data
    GOALMOTION_CACHE_DIR: /cache
    GOALMOTION_SCENE_CACHE_DIR: /cache/scenes
    GOALMOTION_TORCH_THREADS: "1"
    # API keys (`name=key,...`; or GOALMOTION_API_KEYS_FILE with a mounted digest file):
    # without them the API is open to whoever reaches its port, and says so at start-up
    GOALMOTION_API_KEYS: ${GOALMOTION_API_KEYS:-}
    OMP_NUM_THREADS: "1"
    OPENBLAS_NUM_THREADS: "1"
  volumes:
    - scene-cache:/cache
    - ${GOALMOTION_DATA_HOST_DIR:-../shared/data}:/data:ro
  depends_on:
    redis:
      condition: service_healthy
  restart: unless-stopped

services:
  redis:
    image: redis:7-alpine
    command: ["redis-server", "--appendonly", "yes", "--appendfsync", "everysec",
              "--save", ""]
    volumes:
      - redis-data:/data
    healthcheck:
      test: ["CMD", "redis-cli", "ping"]
      interval: 5s
      timeout: 3s
      retries: 10
    restart: unless-stopped

  api:
    <<: *service
    command: ["goalmotion", "serve", "--host", "0.0.0.0", "--port", "8000"]
    ports:
      - "${GOALMOTION_PORT:-8000}:8000"

  worker:
    <<: *service
    command: ["goalmotion", "worker"]
    stop_grace_period: 30s
    healthcheck:
      disable: true

volumes:
  redis-data:
  scene-cache:
