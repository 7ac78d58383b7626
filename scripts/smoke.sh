#!/usr/bin/env bash
# Smoke test with curl only: a real uvicorn, a real Celery worker and Redis. Uploads a synthetic
# tree, creates the job, polls it, fetches graph, labels and pruning. Exits non-zero on any failure.
# Uses its own key prefix, queue and storage directory, and removes them at the end.
set -euo pipefail
cd "$(dirname "$0")/.."
BIN=${VENV:-.venv}/bin
WORK=$(mktemp -d)
PREFIX=smoke-$$-$RANDOM
export TREESKEL_KEY_PREFIX=$PREFIX TREESKEL_QUEUE=$PREFIX TREESKEL_STORAGE_DIR=$WORK/storage
PORT=$("$BIN/python" -c 'import socket; s=socket.socket(); s.bind(("127.0.0.1", 0)); print(s.getsockname()[1])')
API=http://127.0.0.1:$PORT
pids=()

answers() {
  timeout 2 bash -c "exec 3<>/dev/tcp/127.0.0.1/$1 && printf 'PING\r\n' >&3 && head -c 7 <&3" 2>/dev/null | grep -q PONG
}
cleanup() {
  status=$?
  for pid in "${pids[@]}"; do kill "$pid" 2>/dev/null || true; done
  wait 2>/dev/null || true
  "$BIN/python" - <<PY || true
import redis, os
r = redis.Redis.from_url(os.environ["TREESKEL_REDIS_URL"])
keys = list(r.scan_iter(match="$PREFIX:*", count=1000))
if keys:
    r.delete(*keys)
PY
  if [ $status -ne 0 ]; then
    echo "smoke: FAILED; last lines of the logs:" >&2
    tail -n 30 "$WORK"/api.log "$WORK"/worker.log >&2 || true
  fi
  rm -rf "$WORK"
  exit $status
}
trap cleanup EXIT

if [ -z "${TREESKEL_REDIS_URL:-}" ]; then
  if answers 6379; then
    export TREESKEL_REDIS_URL=redis://127.0.0.1:6379/0
  else
    RPORT=$("$BIN/python" -c 'import socket; s=socket.socket(); s.bind(("127.0.0.1", 0)); print(s.getsockname()[1])')
    redis-server --bind 127.0.0.1 --port "$RPORT" --dir "$WORK" --save "" --appendonly no >"$WORK/redis.log" 2>&1 &
    pids+=($!)
    for _ in $(seq 50); do answers "$RPORT" && break; sleep 0.2; done
    export TREESKEL_REDIS_URL=redis://127.0.0.1:$RPORT/0
  fi
fi

fail() { echo "smoke: $*" >&2; exit 1; }
json() { "$BIN/python" -c "import json, sys; print(json.load(sys.stdin)$1)"; }

"$BIN/uvicorn" service.app:app --host 127.0.0.1 --port "$PORT" >"$WORK/api.log" 2>&1 &
pids+=($!)
"$BIN/celery" -A worker.app worker --pool=prefork --concurrency=1 --without-mingle --without-gossip \
  -n "smoke-$$@%h" >"$WORK/worker.log" 2>&1 &
pids+=($!)
"$BIN/treeskel" synth --seed 3 --points 20000 -o "$WORK/tree.ply" >/dev/null
KEY=$("$BIN/treeskel" keys create "smoke-$$")
AUTH="Authorization: Bearer $KEY"

for _ in $(seq 120); do curl -fs "$API/readyz" >/dev/null 2>&1 && break; sleep 0.5; done
curl -fsS "$API/readyz" >/dev/null || fail "the API never became ready (Redis, storage and a worker)"
echo "smoke: API and worker ready on $API"

status=$(curl -s -o /dev/null -w '%{http_code}' "$API/v1/jobs")
[ "$status" = 401 ] || fail "no key should be 401, got $status"

CLOUD=$(curl -fsS -H "$AUTH" -H "Content-Type: application/octet-stream" --data-binary "@$WORK/tree.ply" \
  "$API/v1/clouds?filename=tree.ply")
CLOUD_ID=$(echo "$CLOUD" | json '["id"]')
echo "smoke: uploaded cloud $CLOUD_ID ($(echo "$CLOUD" | json '["n_points"]') points)"

LOCATION=$(curl -fsS -o /dev/null -D - -H "$AUTH" -H "Content-Type: application/json" \
  -d "{\"cloud_id\": \"$CLOUD_ID\", \"params\": {}}" "$API/v1/jobs" | tr -d '\r' | sed -n 's/^[Ll]ocation: //p')
[ -n "$LOCATION" ] || fail "POST /v1/jobs answered without a Location"
echo "smoke: job $LOCATION"

state=queued
for _ in $(seq 600); do
  JOB=$(curl -fsS -H "$AUTH" "$LOCATION")
  state=$(echo "$JOB" | json '["state"]')
  case $state in succeeded|failed|cancelled) break ;; esac
  sleep 0.5
done
[ "$state" = succeeded ] || fail "job ended $state: $JOB"
echo "smoke: job succeeded"

curl -fsS -H "$AUTH" "$LOCATION/graph" -o "$WORK/graph.json"
echo "smoke: graph has $(json '["nodes"].__len__()' <"$WORK/graph.json") nodes"
curl -fsS -H "$AUTH" "$LOCATION/labels" -o "$WORK/labels.json"
[ "$(json '["n_points"]' <"$WORK/labels.json")" = "$(echo "$CLOUD" | json '["n_points"]')" ] || fail "one label per point expected"
curl -fsS -H "$AUTH" -H "Accept: application/x-npy" "$LOCATION/labels" -o "$WORK/labels.npy"
curl -fsS -H "$AUTH" "$LOCATION/labels?format=laz" -o "$WORK/labels.laz"
curl -fsS -H "$AUTH" "$LOCATION/pruning" -o "$WORK/pruning.json"
curl -fsS -H "$AUTH" "$LOCATION/result" -o "$WORK/result.json"
curl -fsS -H "$AUTH" "$LOCATION/preview" -o "$WORK/preview.png"
curl -fsS -H "$AUTH" "$LOCATION/scene" -o "$WORK/scene.glb"
[ "$(head -c 4 "$WORK/scene.glb")" = glTF ] || fail "scene is not a GLB"
echo "smoke: labels (json, npy, laz), pruning ($(json '["candidates"].__len__()' <"$WORK/pruning.json") candidates), result, preview and scene fetched"
echo "smoke: OK"
