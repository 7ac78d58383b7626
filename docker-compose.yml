# api + worker + redis. Create an API key with:
#   docker compose run --rm api treeskel keys create my-tablet
x-treeskel-env: &treeskel-env
  TREESKEL_REDIS_URL: redis://redis:6379/0
  TREESKEL_STORAGE_DIR: /data/storage
  TREESKEL_CORS_ORIGINS: '[]'

services:
  redis:
    image: redis:7-alpine
    command: ["redis-server", "--appendonly", "yes", "--appendfsync", "everysec"]
    volumes:
      - redis-data:/data
    healthcheck:
      test: ["CMD", "redis-cli", "ping"]
      interval: 5s
      timeout: 3s
      retries: 20
    restart: unless-stopped

  api:
    build: .
    image: treeskel:latest
    command: ["uvicorn", "service.app:app", "--host", "0.0.0.0", "--port", "8000", "--proxy-headers"]
    environment: *treeskel-env
    ports:
      - "8000:8000"
    volumes:
      - storage:/data
    depends_on:
      redis:
        condition: service_healthy
    healthcheck:
      test: ["CMD", "python", "-c", "import urllib.request; urllib.request.urlopen('http://127.0.0.1:8000/livez', timeout=4)"]
      interval: 15s
      timeout: 5s
      retries: 5
    restart: unless-stopped

  worker:
    image: treeskel:latest
    command: ["celery", "-A", "worker.app", "worker", "--pool=prefork", "--concurrency=1", "--loglevel=INFO",
              "--without-mingle", "--without-gossip", "-n", "worker@%h"]
    environment: *treeskel-env
    volumes:
      - storage:/data
    depends_on:
      redis:
        condition: service_healthy
      api:
        condition: service_started
    healthcheck:
      # The worker's own heartbeat key in Redis (the one /readyz counts).
      test: ["CMD", "python", "-c", "import socket, redis; from service.settings import get_settings; s = get_settings(); raise SystemExit(0 if redis.Redis.from_url(s.redis_url).exists(s.key('worker', 'worker@' + socket.gethostname())) else 1)"]
      interval: 30s
      timeout: 20s
      retries: 3
    # A job in flight when the worker is stopped goes back to the queue (acks_late); let short ones finish.
    stop_grace_period: 60s
    restart: unless-stopped

volumes:
  redis-data:
  storage:
