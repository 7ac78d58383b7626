# One image for the API and the workers: `uvicorn service.app:app` or `celery -A worker.app worker`.
FROM python:3.11-slim

# open3d's Python module links OpenMP (libgomp1), libusb, and GL/EGL/X11 client libraries at import
# time (even headless); slim images have none of them.
RUN apt-get update \
 && DEBIAN_FRONTEND=noninteractive apt-get install -y --no-install-recommends \
      libgomp1 libusb-1.0-0 libgl1 libegl1 libx11-6 \
 && rm -rf /var/lib/apt/lists/*

RUN useradd --create-home --uid 10001 treeskel \
 && mkdir -p /data /opt/treeskel/models \
 && chown treeskel:treeskel /data /opt/treeskel/models

WORKDIR /app
COPY pyproject.toml README.md ./
COPY treeskel treeskel
COPY service service
COPY worker worker
RUN pip install --no-cache-dir ".[service]"

ENV TREESKEL_MODEL_DIR=/opt/treeskel/models \
    TREESKEL_STORAGE_DIR=/data/storage \
    OMP_NUM_THREADS=2 \
    PYTHONUNBUFFERED=1

USER treeskel
# The default models are built into the image (deterministic, no network at run time).
RUN treeskel train --if-missing --quiet

EXPOSE 8000
HEALTHCHECK --interval=15s --timeout=5s --retries=5 \
  CMD python -c "import urllib.request; urllib.request.urlopen('http://127.0.0.1:8000/livez', timeout=4)" || exit 1
CMD ["uvicorn", "service.app:app", "--host", "0.0.0.0", "--port", "8000", "--proxy-headers"]
