#!/usr/bin/env bash
# Starts Redis (the one on 127.0.0.1:6379 if it answers, else Debian's redis-server on a private
# loopback port), the API (uvicorn) and one Celery worker on this machine, creates a local API key
# and prints a curl example that works as printed. Ctrl-C stops what this script started.
#
#   bash scripts/serve-local.sh            (or: make serve)
#   TREESKEL_PORT=8100 bash scripts/serve-local.sh
set -euo pipefail
cd "$(dirname "$0")/.."
ROOT=$(pwd)
BIN=${VENV:-.venv}/bin
PORT=${TREESKEL_PORT:-8000}
VAR=${TREESKEL_VAR:-$ROOT/var}
mkdir -p "$VAR/log" "$VAR/storage"

answers() {  # host port
  timeout 2 bash -c "exec 3<>/dev/tcp/$1/$2 && printf 'PING\r\n' >&3 && head -c 7 <&3" 2>/dev/null | grep -q PONG
}

pids=()
cleanup() {
  for pid in "${pids[@]}"; do kill "$pid" 2>/dev/null || true; done
  wait 2>/dev/null || true
}
trap cleanup EXIT INT TERM

if [ -n "${TREESKEL_REDIS_URL:-}" ]; then
  echo "serve: using Redis at $TREESKEL_REDIS_URL"
elif answers 127.0.0.1 6379; then
  export TREESKEL_REDIS_URL=redis://127.0.0.1:6379/0
  echo "serve: using the Redis answering on 127.0.0.1:6379"
else
  command -v redis-server >/dev/null || { echo "serve: install redis-server (apt-get install redis-server)" >&2; exit 1; }
  RPORT=${TREESKEL_REDIS_PORT:-6390}
  mkdir -p "$VAR/redis"
  redis-server --bind 127.0.0.1 --port "$RPORT" --dir "$VAR/redis" --appendonly yes --save "" \
    --logfile "$VAR/log/redis.log" &
  pids+=($!)
  for _ in $(seq 50); do answers 127.0.0.1 "$RPORT" && break; sleep 0.2; done
  answers 127.0.0.1 "$RPORT" || { echo "serve: redis-server did not start (see $VAR/log/redis.log)" >&2; exit 1; }
  export TREESKEL_REDIS_URL=redis://127.0.0.1:$RPORT/0
  echo "serve: started redis-server on 127.0.0.1:$RPORT (data in $VAR/redis)"
fi
export TREESKEL_STORAGE_DIR=${TREESKEL_STORAGE_DIR:-$VAR/storage}

"$BIN/uvicorn" service.app:app --host 127.0.0.1 --port "$PORT" >"$VAR/log/api.log" 2>&1 &
pids+=($!)
"$BIN/celery" -A worker.app worker --pool=prefork --concurrency="${TREESKEL_WORKERS:-1}" --loglevel=INFO \
  --without-mingle --without-gossip -n "local@%h" >"$VAR/log/worker.log" 2>&1 &
pids+=($!)

for _ in $(seq 120); do
  curl -fs "http://127.0.0.1:$PORT/readyz" >/dev/null 2>&1 && break
  sleep 0.5
done
curl -fs "http://127.0.0.1:$PORT/readyz" >/dev/null || {
  echo "serve: the API or the worker did not become ready; logs in $VAR/log" >&2; exit 1; }

DEMO=$VAR/demo-tree.ply
[ -f "$DEMO" ] || "$BIN/treeskel" synth --seed 7 --points 50000 -o "$DEMO" >/dev/null
KEY=$("$BIN/treeskel" keys create "local-$(date +%Y%m%d-%H%M%S)-$$")

cat <<MSG

treeskel is running: API http://127.0.0.1:$PORT (docs at /docs), one worker, logs in $VAR/log.
Your API key (shown once): $KEY

Upload a tree and start a job in one request, then poll the Location it answers with:

  curl -s -H "Authorization: Bearer $KEY" -F file=@$DEMO http://127.0.0.1:$PORT/v1/jobs

  curl -s -H "Authorization: Bearer $KEY" http://127.0.0.1:$PORT/v1/jobs/JOB_ID
  curl -s -H "Authorization: Bearer $KEY" http://127.0.0.1:$PORT/v1/jobs/JOB_ID/graph

Ctrl-C stops the API and the worker.
MSG
wait -n "${pids[@]}"
echo "serve: a process exited; see $VAR/log" >&2
